"""`cbil report`: the quick report end to end, its CSV, the prior-naming convention, the reference helpers,
and bad input (one line, exit 2, nothing written)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from inprocess import run_cbil

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def cbil(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "cbil_taichi.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The quick report over the shipped circling priors but the amp one, so that a method without a prior
    is a "not trained" row."""
    import shutil

    base = tmp_path_factory.mktemp("report")
    priors = base / "priors"
    priors.mkdir()
    for stem in ("circling", "circling_task"):
        for ext in (".npz", ".json"):
            shutil.copy(ROOT / "cbil_taichi" / "priors" / (stem + ext), priors)
    out = base / "rep"
    data = ["--data", str(DATA)] if DATA.is_dir() else []  # the recordings are never looked for by default
    res = run_cbil("report", "--out", str(out), "--quick", "--quiet", "--priors", str(priors), *data)
    assert res.returncode == 0, res.stderr
    return out, res


def test_quick_report_files_and_columns(quick):
    from cbil_taichi.report.run import COLUMNS, METHODS, REAL

    out, res = quick
    for name in ("report.md", "report.csv", "report.json", "task_return_curves.png"):
        assert (out / name).is_file(), name
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "temporary files left behind"
    with open(out / "report.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == COLUMNS
        rows = list(reader)
    have_data = (DATA / "trajectorytools_zebrafish100" / "test_trajectories.npy").is_file()
    assert [r["method"] for r in rows] == list(METHODS) + ([REAL] if have_data else [])
    assert {r["entry"] for r in rows} == {"circling_cw"}
    by = {r["method"]: r for r in rows}
    measured_status = "ok" if have_data else "no reference"  # without the recording: APD and return only
    # shipped: circling.npz is cbil, circling_task.npz task-only; no circling amp prior
    assert by["cbil"]["prior"] == "circling.npz" and by["cbil"]["status"] == measured_status
    assert by["task"]["prior"] == "circling_task.npz"
    assert by["amp"]["status"] == "not trained"
    assert all(by["amp"][k] == "" for k in ("latent_js", "apd", "task_return")), "a made-up number for amp"
    measured = [r for r in rows if r["status"] == measured_status and r["method"] != REAL]
    assert len(measured) == 4
    for r in measured:
        assert 0.0 <= float(r["task_return"]) <= 1.0
        assert float(r["task_return_std"]) >= 0.0
        assert float(r["apd"]) > 0.0  # the action noise makes the trajectories differ
        assert float(r["collisions_per_fish_minute"]) >= 0.0
    md = (out / "report.md").read_text()
    assert "| cbil |" in md and "not trained" in md and "0.58" in md  # the paper's cbil value beside
    meta = json.loads((out / "report.json").read_text())
    assert meta["settings"]["episodes"] == 1 and meta["rows"][0]["entry"] == "circling_cw"
    if have_data:
        for r in measured:
            assert 0.0 <= float(r["latent_js"]) <= 1.0
            assert float(r["frechet"]) >= 0.0
            js = [float(r[f"js_{k}"]) for k in ("polarisation", "milling", "nearest_neighbour_distance", "speed",
                                                "turning_rate")]
            assert all(0.0 <= v <= 1.0 for v in js)
            assert float(r["js_mean5"]) == pytest.approx(np.mean(js), abs=1e-5)
        # the recording's own training block, measured as the methods are; no controller figures for it
        real = by[REAL]
        assert 0.0 <= float(real["latent_js"]) < 1.0 and real["apd"] == "" and real["task_return"] == ""
        assert all(0.0 <= float(real[f"js_{k}"]) <= 1.0 for k in ("polarisation", "milling", "speed"))
        assert "real fish, training block" in md
        assert all(r["latent_js_std"] == "" for r in measured)  # one school: no jackknife
        assert (out / "clusters_circling_cw.png").is_file() and (out / "latents_circling_cw.png").is_file()
        ref = meta["references"]["circling_cw"]
        # the shipped circling prior trained on frames 0-240: the held-out block must be the rest
        assert ref["train_frames"] == [0, 240] and ref["held_out_frames"] == [240, 300]
    else:
        assert "Skipped circling_cw" in md
        assert all(r["latent_js"] == "" for r in rows)


def test_bad_inputs_one_line_nothing_written(tmp_path):
    out = tmp_path / "nope"
    res = cbil("report", "--out", str(out), "--task", "spiralling", "--quick")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "spiralling" in res.stderr
    assert not out.exists()
    afile = tmp_path / "file.txt"
    afile.write_text("keep")
    res = run_cbil("report", "--out", str(afile), "--quick")  # the rest in process (tests/inprocess.py)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "is a file" in res.stderr
    assert afile.read_text() == "keep"
    res = run_cbil("report", "--out", "/proc/cbil_report_test", "--quick")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "cannot write" in res.stderr
    res = run_cbil("report", "--out", str(out), "--priors", str(tmp_path / "none"), "--quick")
    assert res.returncode == 2 and "--priors" in res.stderr and not out.exists()
    res = run_cbil("report", "--out", str(out), "--data", str(tmp_path / "none"), "--quick")
    assert res.returncode == 2 and "--data" in res.stderr and not out.exists()


def test_prior_naming_convention(tmp_path):
    from cbil_taichi.report.run import find_ablation, find_prior

    def prior(name, method=None):
        (tmp_path / f"{name}.npz").write_bytes(b"")
        (tmp_path / f"{name}.json").write_text(json.dumps({"method": method} if method else {}))

    prior("swim", "cbil")
    prior("swim_amp", "amp")
    prior("turn")  # no method in its .json: task only
    assert find_prior(tmp_path, "swim", "cbil").name == "swim.npz"
    assert find_prior(tmp_path, "swim", "amp").name == "swim_amp.npz"
    assert find_prior(tmp_path, "swim", "task") is None
    assert find_prior(tmp_path, "turn", "task").name == "turn.npz"
    assert find_prior(tmp_path, "turn", "cbil") is None
    path, label = find_ablation(tmp_path, "swim")
    assert path.name == "swim_amp.npz" and "amp" in label
    prior("swim_noclust", "amp")
    assert find_ablation(tmp_path, "swim")[0].name == "swim_noclust.npz"
    assert find_ablation(tmp_path, "turn") == (None, "not trained")


def test_training_curve_from_the_run_else_the_prior_else_its_final_point(tmp_path):
    from cbil_taichi.report.run import training_curve

    prior = tmp_path / "p.npz"
    meta = {"training_command": "cbil train --out runs/gone --task circling", "steps": 3000,
            "final_task_return": 0.9, "training_curve": {"agent_steps": [1000, 2000, 3000],
                                                         "task_return": [0.2, 0.5, 0.8]}}
    prior.with_suffix(".json").write_text(json.dumps(meta))
    carried = training_curve(prior, tmp_path)
    assert carried["steps"] == [1000.0, 2000.0, 3000.0] and carried["task_return"] == [0.2, 0.5, 0.8]
    assert "training curve" in carried["source"]
    log = tmp_path / "runs" / "gone" / "log.csv"
    log.parent.mkdir(parents=True)
    log.write_text("update,agent_steps,task_return\n1,1500,0.3\n2,3000,\n3,4500,0.7\n")
    from_log = training_curve(prior, tmp_path)  # the run folder wins; a row without a return is skipped
    assert from_log["steps"] == [1500.0, 4500.0] and from_log["task_return"] == [0.3, 0.7]
    del meta["training_curve"]
    prior.with_suffix(".json").write_text(json.dumps(meta))
    log.unlink()
    final = training_curve(prior, tmp_path)
    assert final["steps"] == [3000.0] and final["task_return"] == [0.9] and "final only" in final["source"]


def test_latent_js_jackknife():
    """The spread is over schools: near zero for schools alike, large when one school is elsewhere."""
    from types import SimpleNamespace

    from cbil_taichi.report.run import latent_row

    rng = np.random.default_rng(0)
    ref = SimpleNamespace(held_z=rng.normal(size=(100, 5)))
    school = rng.normal(size=(200, 5))
    groups = np.repeat(np.arange(4), 200)
    alike = latent_row(np.tile(school, (4, 1)), ref, groups)
    assert alike["latent_js_std"] < 0.02
    apart = np.tile(school, (4, 1))
    apart[groups == 3] += 5.0
    far = latent_row(apart, ref, groups)
    assert far["latent_js_std"] > 0.1 and far["latent_js"] > alike["latent_js"]
    assert "latent_js_std" not in latent_row(school, ref, np.zeros(200, int))  # one school: no spread


def test_reference_helpers():
    from cbil_taichi.report.references import copy_parities, grouping_index, load_references, signed_rotation
    from cbil_taichi.video.scene import load_scene

    parities = copy_parities(load_scene("tuna_sea_cage"))
    assert parities[0] == 1 and sorted(parities.tolist()) == [-1] * 4 + [1] * 4
    # a mill in the tracks' pixels (x right, y down, lifted to world X, Z): clockwise is negative
    t = np.arange(60) / 30.0
    phase = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ang = phase[None, :] + 1.0 * t[:, None]  # (x, z) = (cos, sin), from +X towards +Z: about -Y
    pos = np.stack([100 * np.cos(ang), 100 * np.sin(ang)], axis=-1)
    assert np.nanmean(signed_rotation(pos, 30.0, (0.0, 0.0))) < -0.95
    assert np.nanmean(signed_rotation(pos[:, :, ::-1], 30.0, (0.0, 0.0))) > 0.95  # mirrored: the other way
    rng = np.random.default_rng(0)
    spread = rng.uniform(0, 1000, (5, 200, 2))
    assert 0.85 < np.mean(grouping_index(spread, 1000.0 * 1000.0)) < 1.15
    clumped = 500 + rng.normal(0, 20, (5, 200, 2))
    assert np.mean(grouping_index(clumped, 1000.0 * 1000.0)) < 0.2
    specs = load_references()
    assert {"circling_cw", "circling_ccw", "alignment", "aggregation"} <= set(specs)
    for spec in specs.values():
        load_scene(spec.scene)  # every scene it names exists


def test_evaluate_in_matches_evaluate():
    from cbil_taichi.config import TaskConfig, load_species
    from cbil_taichi.env.evaluation import controller_policy, evaluate, evaluation_env
    from cbil_taichi.report.run import evaluate_in
    from cbil_taichi.runtime import init_taichi

    init_taichi()
    task, species = TaskConfig(name="circling"), load_species("tuna")
    want = evaluate(controller_policy("rules"), task, species, episodes=2, seed=3, fish=6, seconds=0.5)
    env = evaluation_env(task, species, 2, 3, 6, 0.5)
    evaluate_in(env, controller_policy("boids"), 3, 0.5)  # a reused environment: another controller first
    got = evaluate_in(env, controller_policy("rules"), 3, 0.5)
    for key in ("task_return", "task_return_std", "collisions_per_fish_minute", "mean_speed"):
        assert got[key] == pytest.approx(want[key], rel=1e-6, abs=1e-9), key


def test_held_out_entries_parse_and_bad_entries_are_one_line():
    from cbil_taichi.errors import UserError
    from cbil_taichi.report.held_out import load_held_out
    from cbil_taichi.video.scene import load_scene

    entries = load_held_out()
    assert {"circling_ring", "free_swimming_open_tank"} <= set(entries)
    ring = entries["circling_ring"]
    # the test split's files, never a training or validation trial
    scene = load_scene("zebrafish_ring")
    names = [p.name for p in ring.files(scene, Path("/data"))]
    assert names == list(scene.test) and not set(names) & set(scene.train + scene.validation)
    open_tank = entries["free_swimming_open_tank"]
    assert [p.name for p in open_tank.files(load_scene("zebrafish_open_tank"), Path("/d"))] == ["trajectories.txt"]
    for text, words in (('[a]\nbehaviour="x"\nscene="zebrafish_ring"\nfolder="f"\nprior="p"\nsplit="holdout"', "split"),
                        ('[a]\nbehaviour="x"\nscene="s"\nfolder="f"\nprior="p"\ncolour=1', "unknown field"),
                        ('[a]\nbehaviour="x"\nscene="s"\nfolder="f"\nprior="p"\n[a.rules]\nrandom={wall_lok=1}', "wall_lok"),
                        ('[a]\nbehaviour="x"\nscene="s"\nfolder="f"\nprior="p"\n[a.rules]\nbirds={x=1}', "birds"),
                        ("[a\n", "not valid TOML")):
        with pytest.raises(UserError, match=words):
            load_held_out(text)


def test_held_out_entry_without_data_is_skipped_in_one_line(tmp_path):
    res = run_cbil("report", "--out", str(tmp_path / "rep"), "--quick", "--quiet", "--task", "circling_ring",
                   "--data", str(tmp_path))
    assert res.returncode == 0, res.stderr
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "**circling_ring** (6 zebrafish" in md and "not found" in md
    assert "## References" not in md  # no classic entry was asked for


@pytest.mark.skipif(not (DATA / "epfl_zebrafish_ring6" / "trial_3_trajectories_nogaps.txt").is_file(),
                    reason="the EPFL ring recordings are not beside the clone")
def test_held_out_ring_entry_quick(tmp_path):
    """The ring's test trials (their first 30 s) against every shipped ring prior and every rule row."""
    from cbil_taichi.report.held_out import RULE_ROWS

    out = tmp_path / "rep"
    res = run_cbil("report", "--out", str(out), "--quick", "--quiet", "--task", "circling_ring", "--data", str(DATA))
    assert res.returncode == 0, res.stderr
    with open(out / "report.csv", newline="") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert list(rows) == ["cbil", "amp", "task", *RULE_ROWS, "real"]
    assert rows["cbil"]["prior"] == "zebrafish_ring.npz" and rows["random"]["prior"].startswith("tuned: wall_look")
    for m, r in rows.items():
        js = [float(r[f"js_{k}"]) for k in ("polarisation", "milling", "nearest_neighbour_distance", "speed",
                                             "turning_rate", "wall_distance")]
        assert all(0.0 <= v <= 1.0 for v in js), m
        assert float(r["js_mean6"]) == pytest.approx(np.mean(js), abs=1e-5)
        assert float(r["js_mean6_low"]) <= float(r["js_mean6_high"])
        assert 0.0 <= float(r["latent_js"]) <= 1.0
        assert r["one_way_fraction"] == "" or float(r["one_way_fraction"]) >= 0.5  # blank: no direction held 5 s
    # the real fish reverse; the circling rule never does; a school that does nothing is far from both
    assert float(rows["real"]["reversal_rate"]) > 0.0 and float(rows["circling"]["reversal_rate"]) == 0.0
    assert float(rows["zeros"]["js_mean6"]) > float(rows["cbil"]["js_mean6"])
    md = (out / "report.md").read_text()
    assert "real fish, each file against the others" in md and "mean of 6, cbil below every rule" in md


def test_the_report_restores_the_thread_count_after_an_error(tmp_path, monkeypatch):
    import torch

    from cbil_taichi.report import run as report_run

    seen = {}

    def fails(*args, **kwargs):
        seen["threads"] = torch.get_num_threads()
        raise RuntimeError("a row failed")

    monkeypatch.setattr(report_run, "_measure_and_write", fails)
    before = torch.get_num_threads()
    with pytest.raises(RuntimeError, match="a row failed"):
        report_run.run_report(tmp_path, [], report_run.ReportSettings.quick(), None, tmp_path)
    assert seen["threads"] == 1 and torch.get_num_threads() == before

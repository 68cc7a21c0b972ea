"""`cbil compare` on short slices of the real ring trials: the table, its invariances, its bad inputs."""

import json
import shutil

import pytest

from inprocess import run_cbil

TRIALS = "epfl_zebrafish_ring6/trial_{}_trajectories_nogaps.txt"
SLICE_FRAMES = 2400  # 160 s of each trial at 15 fps


@pytest.fixture(scope="module")
def slices(tmp_path_factory, request):
    data = request.getfixturevalue("shared_data")
    folder = tmp_path_factory.mktemp("ring")
    paths = []
    for n in (3, 10):
        lines = (data / TRIALS.format(n)).read_text().splitlines(keepends=True)
        path = folder / f"trial_{n}_slice.txt"
        path.write_text("".join(lines[:SLICE_FRAMES + 1]))
        paths.append(path)
    return paths


QUICK = ["--seconds", "20", "--schools", "2", "--bootstrap", "20", "--quiet", "--no-latents"]


def compare(tmp_path, refs, controllers="random,zeros,cbil", name="table.json", extra=()):
    out = tmp_path / name
    r = run_cbil("compare", "--scene", "zebrafish_ring", "--reference", *refs, "--controllers", controllers,
                 "--json", out, *QUICK, *extra)
    assert r.returncode == 0, r.stderr
    return json.loads(out.read_text()), r.stdout


def test_table_copies_and_duplicates(slices, tmp_path):
    table, text = compare(tmp_path, slices, extra=["--rule", 'random={"persistence_s": 0.1}'])
    rows = {row["controller"]: row for row in table["rows"]}
    assert set(rows) == {"random", "random(persistence_s=0.1)", "zeros", "cbil", "real (leave-one-out)"}
    # the variant is another controller: a random walk that changes its mind 15 times as often turns more
    assert rows["random(persistence_s=0.1)"]["turning_rate"] != rows["random"]["turning_rate"]
    # the shipped ring prior swims closer to the fish than a school that does nothing
    assert rows["cbil"]["mean"][0] < rows["zeros"]["mean"][0]
    assert "| random |" in text and "reversals / min" in text
    floor = rows["real (leave-one-out)"]
    # a school that does nothing is farther from the fish than the recording is from itself, on the mean
    # of the statistics, beyond both intervals
    assert rows["zeros"]["mean"][1] > floor["mean"][2]
    assert rows["zeros"]["ring"]["reversal_rate"] < floor["ring"]["reversal_rate"]
    # a file copied to a new name, and a file given twice, change nothing
    copy = tmp_path / "renamed.txt"
    shutil.copy(slices[0], copy)
    again, _ = compare(tmp_path, [copy, slices[1], slices[1]], name="again.json",
                       extra=["--rule", 'random={"persistence_s": 0.1}'])
    assert again["rows"] == table["rows"]


def test_latent_columns_under_the_shipped_mvae(slices, tmp_path):
    out = tmp_path / "latent.json"
    r = run_cbil("compare", "--scene", "zebrafish_ring", "--reference", *slices, "--controllers", "zeros",
                 "--json", out, "--seconds", "20", "--schools", "2", "--bootstrap", "3", "--quiet")
    assert r.returncode == 0, r.stderr
    rows = {row["controller"]: row for row in json.loads(out.read_text())["rows"]}
    assert "latent JS (mvae)" in r.stdout and json.loads(out.read_text())["mvaes"] == ["mvae"]
    # a school that does nothing is farther from the fish in latent space than the fish are from themselves
    assert rows["zeros"]["latent_0"]["latent_js"][0] > rows["real (leave-one-out)"]["latent_0"]["latent_js"][0]


@pytest.mark.parametrize("case, match", [
    ("missing", "does not exist"),
    ("empty", "empty file"),
    ("format", "unknown track format"),
    ("short", "give a longer recording"),
    ("outside", "outside scene"),
    ("controller", "unknown controller"),
    ("scene", "unknown scene"),
    ("prior twice", "given twice"),
    ("rule", "--rule"),
    ("rule field", "unknown"),
])
def test_bad_inputs_exit_2_with_one_line_and_write_nothing(slices, tmp_path, case, match):
    ref = slices[0]
    scene, controllers = "zebrafish_ring", "random"
    if case == "missing":
        ref = tmp_path / "nope.txt"
    elif case == "empty":
        ref = tmp_path / "empty.txt"
        ref.write_text("")
    elif case == "format":
        ref = tmp_path / "tracks.json"
        ref.write_text("{}")
    elif case == "short":
        ref = tmp_path / "short.txt"
        ref.write_text("".join(slices[0].read_text().splitlines(keepends=True)[:100]))
    elif case == "outside":
        ref = tmp_path / "far.txt"
        lines = slices[0].read_text().splitlines()
        shifted = [lines[0]] + ["\t".join(str(float(v) + 5000.0) if i % 3 != 2 and v != "NaN" else v
                                          for i, v in enumerate(row.split("\t")) if v != "")
                                for row in lines[1:300]]
        ref.write_text("\n".join(shifted) + "\n")
    elif case == "controller":
        controllers = "random,sharks"
    elif case in ("rule", "rule field"):
        bad = "random={persistence_s: 3}" if case == "rule" else 'boids={"shoal": 3}'
        out = tmp_path / "out.json"
        r = run_cbil("compare", "--scene", scene, "--reference", ref, "--rule", bad, "--json", out, *QUICK)
        assert r.returncode == 2 and match in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert not out.exists()
        return
    elif case == "prior twice":
        from cbil_taichi.shot import shipped_prior

        prior = str(shipped_prior("none", "zebrafish"))
        r = run_cbil("compare", "--scene", "zebrafish_ring", "--reference", ref, "--prior", prior, "--prior", prior,
                     "--json", tmp_path / "out.json", *QUICK)
        assert r.returncode == 2 and match in r.stderr and r.stderr.count("\n") == 1, r.stderr
        return
    else:
        scene = "coral_reef"
    out = tmp_path / "out.json"
    r = run_cbil("compare", "--scene", scene, "--reference", ref, "--controllers", controllers, "--json", out,
                 *QUICK)
    assert r.returncode == 2 and match in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()


def test_split_picks_the_held_out_block_of_one_recording(shared_data, tmp_path):
    """The open tank is one recording: --split test compares against its last block only (frames 12000-14999
    at 30 fps: at most 1.7 minutes), --split validation against another block of the same length."""
    ref = shared_data / "tracktor_zebrafish5" / "trajectories.txt"
    tables = {}
    for split in ("test", "validation"):
        out = tmp_path / f"{split}.json"
        r = run_cbil("compare", "--scene", "zebrafish_open_tank", "--reference", ref, "--split", split,
                     "--controllers", "zeros", "--json", out, *QUICK)
        assert r.returncode == 0, r.stderr
        tables[split] = (r.stdout, json.loads(out.read_text()))
    import re

    for split, (text, _) in tables.items():
        minutes = float(re.search(r"file\(s\), ([0-9.]+) min", text).group(1))
        assert 0.5 < minutes <= 1.7, (split, minutes)   # pieces of 10 s or more between the tracker's gaps
    assert tables["test"][1]["rows"] != tables["validation"][1]["rows"]

"""The species library: every built-in species runs every task it supports, and bad species files are
refused with one line naming the field and the file (exit code 2 through the CLI, nothing written)."""

import os
import subprocess
import sys
from pathlib import Path

import inprocess
import numpy as np
import pytest

from cbil_taichi.config import (REQUIRED_SPECIES_FIELDS, TASKS, SimConfig, TaskConfig, builtin_species, default_cage,
                                load_species)
from cbil_taichi.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "tuna_circle.py"
FISH_TASKS = tuple(t for t in TASKS if t != "none")
TASKS_BY_KIND = {"fish": FISH_TASKS, "bird": FISH_TASKS}
"""The tasks each kind of species supports with the rule controllers (birds in flight, their default mode;
walking birds are checked by the bird tests)."""
STEPS = 45  # 1.5 s at 30 Hz per task


def test_the_library_has_the_papers_fish():
    names = set(builtin_species())
    assert {"tuna", "shark", "sardine", "angelfish", "salmon", "sea_bream", "zebrafish"} <= names
    for name in names:
        assert load_species(name).name == name, "a built-in's name is its file name"


@pytest.mark.parametrize("name", [n for n in builtin_species() if load_species(n).kind in TASKS_BY_KIND])
def test_species_runs_every_task_it_supports_inside_its_cage(name):
    """One School per species in its own default volume (the sea cage, a bird's patch of sky), 12 agents,
    every supported task in turn with its rule controller."""
    from cbil_taichi.runtime import init_taichi
    from cbil_taichi.shot import ShotSettings, build_controller
    from cbil_taichi.sim.school import School

    init_taichi()
    species = load_species(name)
    cage = default_cage(species).validate()
    bottom, top = cage.bounds_y(species.kind)
    tasks = [TaskConfig(name=t).validate() for t in TASKS_BY_KIND[species.kind]]
    school = School(species, cage, SimConfig(num_agents=12, seed=3),
                    neighbour_radius=max([species.neighbour_radius] + [t.radius for t in tasks]))
    settings = ShotSettings(out=Path("unused.usda"), species=name, controller="rules")
    hx, hy, hz = cage.half_extents
    for task in tasks:
        school.reset(3, heading="random")
        controller = build_controller(settings, task, None)
        controller.bind(school)
        start = school.state_numpy()["positions"]
        for step in range(STEPS):
            school.step(controller.act(school))
            if step % 5 == 4 or step == STEPS - 1:
                s = school.state_numpy()
                p = s["positions"]
                assert all(np.all(np.isfinite(s[k])) for k in ("positions", "orientations", "speeds")), \
                    f"{name} {task.name}: NaN at step {step}"
                # the centres stay inside the volume (1 mm of float slack)
                if cage.shape == "cylinder":
                    inside = np.hypot(p[:, 0], p[:, 2]) <= hx + 1e-3
                else:
                    inside = (np.abs(p[:, 0]) <= hx + 1e-3) & (np.abs(p[:, 2]) <= hz + 1e-3)
                inside &= (p[:, 1] >= bottom - 1e-3) & (p[:, 1] <= top + 1e-3)
                assert np.all(inside), f"{name} {task.name} left its volume at step {step}"
                low, high = species.speed_range
                scale = school.variation.speed_scales  # a bird's own range (species speed_jitter; 1 for fish)
                assert np.all((s["speeds"] >= low * scale - 1e-4) & (s["speeds"] <= high * scale + 1e-4))
        moved = np.linalg.norm(school.state_numpy()["positions"] - start, axis=1)
        # straight-line travel: turns and the collision pushes shorten some fish's, not the school's
        assert np.median(moved) > 0.5 * species.speed_range[0] * STEPS * school.dt, f"{name} {task.name}: stalled"


def test_every_kind_in_the_library_is_covered():
    kinds = {load_species(n).kind for n in builtin_species()}
    assert kinds <= set(TASKS_BY_KIND), kinds


def _write_species(path: Path, drop=(), **changes) -> Path:
    """A copy of the tuna file with ``changes`` (TOML literals; 'rig.x' for [rig] fields) and the ``drop``
    fields removed; dropping 'rig' removes the whole [rig] table."""
    lines = (ROOT / "cbil_taichi" / "species" / "tuna.toml").read_text().splitlines()
    out, section = [], None
    for line in lines:
        if line.startswith("["):
            section = line.strip("[]")
        if section is not None and section in drop:
            continue
        key = line.split("=")[0].strip() if "=" in line and not line.startswith("#") else None
        full = key if section is None else f"{section}.{key}"
        if key is not None and (full in drop or full in changes):
            if full in changes:
                out.append(f"{key} = {changes.pop(full)}")
            continue
        out.append(line)
    for key, value in changes.items():  # new fields: top level first, [rig] and [swim] at their table
        table, _, field = key.rpartition(".")
        if not table:
            out.insert(next(i for i, l in enumerate(out) if l.startswith("name")), f"{field} = {value}")
        else:
            at = next((i for i, l in enumerate(out) if l == f"[{table}]"), None)
            if at is None:
                out += ["", f"[{table}]"]
                at = len(out) - 1
            out.insert(at + 1, f"{field} = {value}")
    path.write_text("\n".join(out) + "\n")
    return path


BAD_FILES = {  # case -> (edits, what the one line must name)
    "missing field": (dict(drop=("max_speed",)), "missing field(s) max_speed"),
    "out of range": (dict(max_yaw_deg="90.0"), "max_yaw_deg = 90.0 must be <= 45.0"),
    "unknown kind": (dict(kind='"whale"'), "kind = 'whale' must be one of"),
    "rig cannot be built": ({"rig.peduncle_ratio": "0.4"}, "[rig]: peduncle_ratio = 0.4"),
}


def run_example(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONUNBUFFERED="1"))


def run_in_process(*args: str) -> subprocess.CompletedProcess:
    return inprocess.run_example(EXAMPLE.name, *args)


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_species_file_is_one_line_exit_2_and_nothing_written(tmp_path, case):
    edits, needle = BAD_FILES[case]
    bad = _write_species(tmp_path / "bad.toml", **edits)
    before = set(tmp_path.rglob("*"))
    run = run_example if case == next(iter(BAD_FILES)) else run_in_process  # one through the real script
    proc = run("--out", str(tmp_path / "shot" / "tuna.usda"), "--species", str(bad), "--fish", "3", "--seconds", "0.2")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and str(bad) in lines[0], proc.stderr
    assert set(tmp_path.rglob("*")) == before, "nothing written, not even the output folder"


IN_PROCESS = {
    "colour not a list": (dict(color='"red"'), "color = 'red' must be a list of three numbers"),
    "colour out of range": (dict(color="[0.2, 1.5, 0.2]"), "color = [0.2, 1.5, 0.2] must be three numbers in [0, 1]"),
    "unknown field": (dict(wingspan="1.0"), "unknown field(s) wingspan"),
    "unknown rig field": ({"rig.fin_count": "3"}, "unknown [rig] field(s) fin_count"),
    "rig value not a number": ({"rig.caudal_span": '"wide"'}, "[rig]: caudal_span = 'wide' must be a finite number"),
    "rig out of range": ({"rig.dorsal_fin_start": "0.9"}, "[rig]: dorsal_fin_start = 0.9"),
    "rig integer": ({"rig.num_joints": "6.5"}, "[rig]: num_joints = 6.5 must be an integer"),
    "rig not a table": (dict(rig="3", drop=("rig",)), "rig = 3 must be a table"),
    "swim out of range": ({"swim.tail_amplitude": "2.0"}, "[swim]: tail_amplitude = 2.0 must be <= 0.5"),
    "swim frequencies": ({"swim.min_frequency": "5.0", "swim.max_frequency": "2.0"}, "[swim]: min_frequency (5.0)"),
    "unknown swim field": ({"swim.stroke": "1.0"}, "unknown [swim] field(s) stroke"),
    "empty name": (dict(name='""'), "name = '' must be a non-empty string"),
}


@pytest.mark.parametrize("case", list(IN_PROCESS))
def test_species_file_errors_name_the_field_and_the_file(tmp_path, case):
    edits, needle = IN_PROCESS[case]
    bad = _write_species(tmp_path / "bad.toml", **edits)
    with pytest.raises(UserError) as err:
        load_species(bad)
    message = str(err.value)
    assert needle in message and f"species file {bad}" in message and "\n" not in message, message


def test_a_complete_user_file_loads_and_missing_fields_are_all_named(tmp_path):
    good = _write_species(tmp_path / "mine.toml", name='"mine"', body_length="0.5")
    assert load_species(good).body_length == 0.5 and load_species(good).name == "mine"
    bare = tmp_path / "bare.toml"
    bare.write_text('name = "bare"\nkind = "fish"\n')
    with pytest.raises(UserError, match="missing field") as err:
        load_species(bare)
    for field in REQUIRED_SPECIES_FIELDS[2:]:
        assert field in str(err.value)

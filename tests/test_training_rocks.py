"""`cbil train --obstacles N`: random rocks in the training cage that a fish collides with as with a wall, that
observation version 2 shows it, and that no fish is laid out or respawned inside."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cbil_taichi.cli import main


def _cage_and_species():
    from cbil_taichi.config import default_cage, load_species

    tuna = load_species("tuna")
    return default_cage(tuna), tuna


def test_rocks_are_closed_apart_inside_the_cage_and_the_same_for_a_seed():
    from cbil_taichi.env.rocks import ROCK_GAP_BL, place_rocks

    cage, tuna = _cage_and_species()
    rocks = place_rocks(cage, tuna, 5, seed=3)
    assert len(rocks) == 5 and all(r.is_watertight and r.is_convex for r in rocks)
    for r in rocks:
        assert np.all(cage.side_clearance(r.vertices) >= ROCK_GAP_BL * tuna.body_length - 1e-6)
        lo, hi = cage.bounds_y("fish")
        assert r.vertices[:, 1].min() >= lo - 1e-6 and r.vertices[:, 1].max() <= hi - ROCK_GAP_BL * tuna.body_length
    centres = np.array([r.bounds.mean(axis=0) for r in rocks])
    assert min(np.linalg.norm(a - b) for i, a in enumerate(centres) for b in centres[i + 1:]) > 1.0
    again = place_rocks(cage, tuna, 5, seed=3)
    assert all(np.array_equal(a.vertices, b.vertices) for a, b in zip(rocks, again))
    assert not np.array_equal(place_rocks(cage, tuna, 5, seed=4)[0].vertices, rocks[0].vertices)


def test_a_fish_in_a_rock_collides_sees_it_and_none_starts_or_respawns_inside(tmp_path, monkeypatch):
    monkeypatch.setenv("CBIL_CACHE_DIR", str(tmp_path))
    import torch

    from cbil_taichi.config import TaskConfig
    from cbil_taichi.env.rocks import training_obstacles
    from cbil_taichi.env.vec_env import SchoolEnv

    cage, tuna = _cage_and_species()
    field = training_obstacles(cage, tuna, 5, seed=1)
    env = SchoolEnv(tuna, cage, TaskConfig(name="circling"), num_envs=2, agents_per_env=30, seed=1, obstacles=field)
    obs = env.reset(seed=1)
    pos = env.school.pos.to_numpy()
    assert field.sample(pos)[0].min() > 0.3 * tuna.body_length  # laid out clear of every rock
    # one fish moved deep into a rock: a collision, and its observation's clearance is 0
    candidates = np.random.default_rng(0).uniform(*field.obstacles.static.bounds, (4000, 3))
    deep = candidates[np.argmin(field.sample(candidates)[0])]
    assert field.sample(deep[None])[0][0] < 0
    pos[0] = deep
    env.school.pos.from_numpy(pos.astype(np.float32))
    zero = torch.zeros(env.num_agents, 3)
    obs, _, terminated, _, info = env.step(zero)
    assert bool(info["reward_terms"]["collisions"][0]) and bool(terminated[0])
    assert float(info["final_obs"][0, 3]) == 0.0  # clearance 0: the rock is the nearest surface
    assert field.sample(env.school.pos.to_numpy()[:1])[0][0] > 0  # respawned out of it
    assert not terminated[1:].all()


def test_train_with_obstacles_records_them_and_refuses_too_many(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("CBIL_CACHE_DIR", str(tmp_path))
    out = tmp_path / "r"
    tiny = ["--envs", "2", "--fish", "8", "--checkpoint-seconds", "0", "--eval-seconds", "0", "--quiet"]
    assert main(["train", "--task", "alignment", "--out", str(out), "--steps", "1024", "--obstacles", "3", *tiny]) == 0
    meta = json.loads((out / "prior.json").read_text())
    assert meta["training_obstacles"] == {"rocks": 3, "seed": 0} and meta["obs_layout_version"] == 2
    assert json.loads((out / "run.json").read_text())["run"]["obstacles"] == 3
    capsys.readouterr()
    assert main(["train", "--task", "alignment", "--out", str(tmp_path / "many"), "--obstacles", "40", *tiny]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--obstacles 40" in err[0] and "fewer" in err[0]
    assert not (tmp_path / "many").exists()

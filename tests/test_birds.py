"""Birds by configuration: flight (stall, climb and dive limits, banking) and walking on the same School,
the bird rig with its flap and walk cycles, and the bird examples written to USD."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cbil_taichi.controllers.base import ZeroController
from cbil_taichi.config import CageConfig, SimConfig, default_cage, load_species
from cbil_taichi.errors import UserError


def _usd_birds(path):
    """Per SkelRoot: translations [T, 3], orientations [T, 4] (w, x, y, z), scale, joint names,
    joint translations [T, J, 3] and rotations [T, J, 4] (w, x, y, z)."""
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(str(path))
    start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
    birds = []
    for prim in stage.Traverse():
        if not prim.IsA(UsdSkel.Root):
            continue
        anim = UsdSkel.Animation(prim.GetChild("Anim"))
        tr = prim.GetAttribute("xformOp:translate")
        ori = prim.GetAttribute("xformOp:orient")
        scale = float(prim.GetAttribute("xformOp:scale").Get()[0])
        frames = range(start, end + 1)
        q = [ori.Get(t) for t in frames]
        birds.append({
            "name": prim.GetName(),
            "translate": np.array([tuple(tr.Get(t)) for t in frames]),
            "orient": np.array([[x.GetReal(), *x.GetImaginary()] for x in q]),
            "scale": scale,
            "joints": list(anim.GetJointsAttr().Get()),
            "joint_translations": np.array([np.array(anim.GetTranslationsAttr().Get(t)) for t in frames]),
            "joint_rotations": np.array([[[r.GetReal(), *r.GetImaginary()] for r in anim.GetRotationsAttr().Get(t)]
                                         for t in frames]),
        })
    return birds


def _joint_world(rig, bird, leaf: str) -> np.ndarray:
    """World positions [T, 3] of one joint of a bird read back from USD."""
    from cbil_taichi.rigs.skinning import joint_world_transforms
    from cbil_taichi.sim.orientation import rotate_np

    j = [n.rpartition("/")[2] for n in rig.joint_names].index(leaf)
    world = joint_world_transforms(rig, bird["joint_rotations"], bird["joint_translations"])
    local = world[:, j, 3, :3] * bird["scale"]
    return bird["translate"] + rotate_np(bird["orient"], local)


# ----------------------------------------------------------------------------- configuration

def test_bird_species_load_and_modes():
    jackdaw = load_species("jackdaw")
    assert jackdaw.kind == "bird" and jackdaw.mode == "fly"
    assert jackdaw.cruise_speed == pytest.approx(11.3)  # the tracks' median speed
    cage = default_cage(jackdaw).validate()
    assert cage.surface is False and cage.bounds_y("bird") == (0.0, 60.0)
    walker = jackdaw.with_mode("walk")
    assert walker.speed_range == (jackdaw.walk_min_speed, jackdaw.walk_max_speed)
    with pytest.raises(UserError, match="mode = 'walk' must be one of swim"):
        load_species("tuna").with_mode("walk")
    with pytest.raises(UserError, match="mode = 'swim' must be one of fly, walk"):
        jackdaw.with_mode("swim")
    with pytest.raises(UserError, match="climb_limit_deg"):
        dataclasses.replace(jackdaw, climb_limit_deg=40.0).validate()  # steeper than the dive limit
    with pytest.raises(UserError, match="comfort_distance_bl"):
        dataclasses.replace(jackdaw, comfort_distance_bl=(1.0, 3.0)).validate()  # inside the collision distance
    with pytest.raises(UserError, match="speed_jitter"):
        dataclasses.replace(load_species("tuna"), speed_jitter=0.1).validate()  # fish share one range
    starling = load_species("starling")
    assert starling.kind == "bird" and starling.wingbeat_hz > jackdaw.wingbeat_hz


def test_bad_bird_species_file_is_one_line(tmp_path):
    text = (load_species.__globals__["resources"].files("cbil_taichi.species")
            .joinpath("jackdaw.toml").read_text())
    bad = tmp_path / "bird.toml"
    bad.write_text(text.replace('mode = "fly"', 'mode = "hover"'))
    with pytest.raises(UserError, match=r"mode = 'hover' must be one of fly, walk"):
        load_species(bad)
    bad.write_text(text.replace("surface = false", "surface = false\nheight = 3"))
    with pytest.raises(UserError, match=r"\[cage\].*height"):
        load_species(bad)
    bad.write_text(text.replace("wing_span = 2.1", "wing_span = -1"))
    with pytest.raises(UserError, match=r"\[rig\] wing_span"):
        load_species(bad)


def test_fish_refuse_open_sky():
    from cbil_taichi.sim.school import School

    with pytest.raises(UserError, match="surface = false"):
        School(load_species("tuna"), CageConfig(surface=False), SimConfig(num_agents=4))


# ----------------------------------------------------------------------------- flight and walking

def _school(mode="fly", n=6, training=False, seed=1):
    from cbil_taichi.sim.school import School

    species = load_species("jackdaw").with_mode(mode)
    school = School(species, default_cage(species), SimConfig(num_agents=n, seed=seed,
                                                               mode="training" if training else "animation"))
    school.reset(seed, heading="aligned")
    return school


def _run(school, action, steps):
    a = np.tile(np.asarray(action, np.float32), (school.num_agents, 1))
    for _ in range(steps):
        school.step(a)
    return school.state_numpy()


def test_flight_stall_climb_dive_and_bank():
    from cbil_taichi.sim.school import GRAVITY

    school = _school()
    s = school.species
    stall = s.min_speed * school.variation.speed_scales  # each bird's own
    # full brake and full climb: never below the stall speed, and no climbing at it
    _run(school, (-1.0, 0.0, 1.0), 90)
    assert np.all(school.speed.to_numpy() >= stall - 1e-4)
    assert school.pitch.to_numpy().max() <= 1e-4
    # speed up, then climb: the pitch stops at the climb limit and climbing costs speed
    _run(school, (1.0, 0.0, 0.0), 90)
    v0 = float(school.speed.to_numpy().mean())
    _run(school, (0.0, 0.0, 1.0), 60)
    assert school.pitch.to_numpy().max() == pytest.approx(s.climb_limit_rad, abs=1e-4)
    assert school.speed.to_numpy().mean() < v0 - 1.0
    # dive: steeper than the climb, and it gains speed
    v1 = float(school.speed.to_numpy().mean())
    _run(school, (0.0, 0.0, -1.0), 60)
    assert school.pitch.to_numpy().min() == pytest.approx(-s.pitch_limit_rad, abs=1e-4)
    assert s.pitch_limit_rad > s.climb_limit_rad
    assert school.speed.to_numpy().mean() > v1
    # a steady left turn (yaw rate > 0) banks left: roll = -atan(w v / g), the right wing (+Z) up
    _run(school, (0.0, 0.0, 1.0), 30)  # level off
    st = _run(school, (0.0, 1.0, 0.0), 45)
    w = s.max_yaw_rad / school.dt
    expected = -np.minimum(np.arctan2(w * st["speeds"], GRAVITY), s.max_bank_rad)
    assert np.allclose(st["rolls"], expected, atol=0.02)
    from cbil_taichi.sim.orientation import rotate_np

    right_wing = rotate_np(st["orientations"], np.array([0.0, 0.0, 1.0]))
    assert np.all(right_wing[:, 1] > 0.5)
    assert np.all(st["positions"][:, 1] > 0.0)


def test_flight_ground_is_a_collision_and_sky_is_open():
    school = _school(training=True)
    pos = school.pos.to_numpy()
    pos[0, 1] = 0.05  # on the ground
    pos[1, 1] = 70.0  # above the soft ceiling (60 m): open sky, no collision
    school.pos.from_numpy(pos)
    school.step(np.zeros((school.num_agents, 3), np.float32))
    hit = school.collided.to_numpy()
    assert hit[0] == 1 and hit[1] == 0


def test_birds_fly_at_their_own_preferred_speeds():
    from cbil_taichi.controllers.boids import BoidsController

    school = _school(n=30)
    scales = school.variation.speed_scales
    assert 0.05 < scales.std() < 0.13 and school.species.speed_jitter == pytest.approx(0.09)
    boids = BoidsController()
    boids.bind(school)
    for _ in range(90):
        school.step(boids.act(school))
    speeds = school.speed.to_numpy()
    # every rule steers to its own cruise speed: the flock's speeds spread as the real jackdaws' do
    assert np.allclose(speeds, school.species.cruise_speed * scales, rtol=0.02)


def test_walking_stays_on_the_ground():
    school = _school("walk", n=10)
    s = school.species
    assert np.all(school.pos.to_numpy()[:, 1] == 0.0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        school.step(rng.uniform(-1, 1, (school.num_agents, 3)).astype(np.float32))
    st = school.state_numpy()
    assert np.all(st["positions"][:, 1] == 0.0)
    assert np.all(school.pitch.to_numpy() == 0.0) and np.all(st["rolls"] == 0.0)
    scales = school.variation.speed_scales
    assert np.all(st["speeds"] >= s.walk_min_speed * scales - 1e-5)
    assert np.all(st["speeds"] <= s.walk_max_speed * scales + 1e-5)


# ----------------------------------------------------------------------------- rig and cycles

def test_bird_rig_and_flap_cycle():
    from cbil_taichi.cache import AnimationCache
    from cbil_taichi.rigs.bird import BirdRigParams, build_bird_rig
    from cbil_taichi.rigs.flap import BirdMotion, animate_bird, wingbeat_frequency
    from cbil_taichi.rigs.skinning import linear_blend_skin

    rig = build_bird_rig(BirdRigParams(), "jackdaw")
    leaves = [n.rpartition("/")[2] for n in rig.joint_names]
    for side in "rl":
        assert {f"shoulder_{side}", f"elbow_{side}", f"wrist_{side}", f"foot_{side}"} <= set(leaves)
    assert {"neck", "head", "tail"} <= set(leaves)
    span = rig.points[:, 2].max() - rig.points[:, 2].min()
    assert span == pytest.approx(BirdRigParams().wing_span, rel=0.02)
    motion = BirdMotion(wingbeat_hz=4.3, cruise_speed=11.3, speed_exponent=0.17)
    assert wingbeat_frequency(11.3, motion, 30.0) == pytest.approx(4.3)
    assert wingbeat_frequency(14.0, motion, 30.0) > 4.3
    t, n = 60, 2
    q = np.zeros((t, n, 4), np.float32)
    q[..., 0] = 1.0
    cache = AnimationCache(positions=np.zeros((t, n, 3), np.float32), orientations=q,
                           speeds=np.full((t, n), 11.3, np.float32), turn_rates=np.zeros((t, n), np.float32),
                           ids=np.arange(n, dtype=np.int32), body_lengths=np.full(n, 0.33, np.float32),
                           colors=np.zeros((n, 3), np.float32), phase_offsets=np.array([0.0, 1.0], np.float32),
                           fps=30.0, species="jackdaw")
    anim = animate_bird(rig, cache, motion)
    tip = np.argmax(rig.points[:, 2])  # right wing tip
    pts = linear_blend_skin(rig, anim.rotations[:, 0], anim.translations[:, 0])
    heights = pts[:, tip, 1]
    # the tip rises and falls with the beat, 4.3 times a second: 2 s -> 8 or 9 crossings of its mean
    crossings = np.sum(np.diff(np.sign(heights - heights.mean())) != 0)
    assert 2 * 8 - 1 <= crossings <= 2 * 9 + 1
    assert heights.max() - heights.min() > 0.5  # body lengths
    # gliding: the wing holds still
    glide = dataclasses.replace(cache, orientations=np.tile(
        np.array([math.cos(-0.1), 0, 0, math.sin(-0.1)], np.float32), (t, n, 1)))  # pitched 11.5 deg down
    still = linear_blend_skin(rig, animate_bird(rig, glide, motion).rotations[10:, 0])[:, tip, 1]
    assert still.max() - still.min() < 0.05


# ----------------------------------------------------------------------------- the examples

def test_birds_walk_example_keeps_feet_on_the_ground(tmp_path):
    import runpy

    from cbil_taichi.shot import build_rig

    main = runpy.run_path("examples/birds_walk.py")["main"]
    out = tmp_path / "walk.usda"
    assert main(["--out", str(out), "--birds", "6", "--seconds", "3"]) == 0
    birds = _usd_birds(out)
    assert len(birds) == 6
    rig = build_rig(load_species("jackdaw"))
    for bird in birds:
        feet = np.stack([_joint_world(rig, bird, "foot_r")[:, 1], _joint_world(rig, bird, "foot_l")[:, 1]])
        assert np.abs(feet.min(axis=0)).max() < 0.01  # the lower foot on the ground plane, every frame
        assert feet.min() > -0.01
        assert (feet.max(axis=0) > 0.005).mean() > 0.3  # and the other lifts while it swings
        head = bird["joint_translations"][:, [n.rpartition("/")[2] for n in bird["joints"]].index("head"), 0]
        bob = head - head.mean()
        assert bob.max() - bob.min() > 0.02  # body lengths
        assert np.sum(np.diff(np.sign(bob)) != 0) >= 6  # it bobs, step after step


def test_birds_flock_example(tmp_path):
    import runpy

    main = runpy.run_path("examples/birds_flock.py")["main"]
    out = tmp_path / "flock.usda"
    assert main(["--out", str(out), "--birds", "60", "--seconds", "5"]) == 0
    birds = _usd_birds(out)
    assert len(birds) == 60
    assert sorted(b["name"] for b in birds) == [f"bird_{i:04d}" for i in range(60)]
    cage = default_cage(load_species("jackdaw"))
    for bird in birds:
        y = bird["translate"][:, 1]
        assert y.min() > bird["scale"]  # above the ground by more than a body length, every frame
        assert y.max() < cage.depth
        assert np.abs(bird["translate"][:, [0, 2]]).max() < cage.width / 2
        names = [n.rpartition("/")[2] for n in bird["joints"]]
        for joint in ("shoulder_r", "elbow_l", "wrist_r"):
            r = bird["joint_rotations"][:, names.index(joint)]
            assert r.std(axis=0).max() > 0.02, joint  # the wing joints rotate over time
    # banked turns show in the orientation: some bird rolls by more than 5 degrees at some frame
    from cbil_taichi.sim.orientation import rotate_np

    rolls = [np.abs(rotate_np(b["orient"], np.array([0.0, 0.0, 1.0]))[:, 1]).max() for b in birds]
    assert max(rolls) > math.sin(math.radians(5.0))
    # per-bird variation: sizes and phases differ
    assert len({round(b["scale"], 5) for b in birds}) > 50


# ----------------------------------------------------------------------------- the bird prior

def _flock_order(controller=None, seed: int = 2):
    """(polarisation, median nearest-neighbour distance in body lengths) over the last 2 s of a 6 s
    jackdaw alignment shot from the training start (headings within +-45 degrees of one direction)."""
    from pathlib import Path

    from cbil_taichi.metrics.collective import nearest_neighbour_distance, polarisation
    from cbil_taichi.shot import ShotSettings, simulate_shot

    settings = ShotSettings(out=Path("unused.usda"), fish=30, seconds=6.0, seed=seed, task="alignment",
                            species="jackdaw", start="training")
    cache, _ = simulate_shot(settings, controller)
    last = cache.positions[-int(2 * cache.fps):]
    bl = float(np.mean(cache.body_lengths))
    return (float(np.mean(polarisation(last, cache.fps, bl))),
            float(np.median(nearest_neighbour_distance(last, bl))))


def test_jackdaw_prior_aligns_the_flock_where_zero_actions_do_not():
    prior_pol, prior_nn = _flock_order()
    zero_pol, zero_nn = _flock_order(ZeroController())
    assert prior_pol >= 0.97, f"prior polarisation {prior_pol:.3f} (zero actions {zero_pol:.3f})"
    assert zero_pol < 0.95, f"zero actions pass: polarisation {zero_pol:.3f} (prior {prior_pol:.3f})"
    # and it stays one flock, at the real jackdaws' spacing (median 5.2 body lengths), where zero actions scatter
    assert 2.5 < prior_nn < 10.0, prior_nn
    assert zero_nn > prior_nn


def test_a_task_without_a_prior_for_the_species_names_the_ones_that_have_one(tmp_path, capsys):
    from cbil_taichi import cli

    out = tmp_path / "j.usda"
    assert cli.main(["simulate", "--species", "jackdaw", "--out", str(out), "--seconds", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "jackdaw has priors for --task alignment" in err, err
    assert not out.exists() and not list(tmp_path.iterdir())


def test_the_jackdaw_rig_has_a_jackdaws_size_and_a_short_neck():
    """33-34 cm from bill to tail and 64-73 cm across the wings (Collins Bird Guide), each within 10 %; the
    neck no longer than the head."""
    import numpy as np

    from cbil_taichi.config import load_species
    from cbil_taichi.rigs.bird import BirdRigParams
    from cbil_taichi.shot import build_rig

    species = load_species("jackdaw")
    rig = build_rig(species)
    pts = rig.points * species.body_length
    wings = np.concatenate([pts[a:b] for name, a, b in rig.parts if name.startswith("wing")])
    length, span = pts[:, 0].max() - pts[:, 0].min(), wings[:, 2].max() - wings[:, 2].min()
    assert abs(length - 0.335) <= 0.1 * 0.335 and abs(span - 0.685) <= 0.1 * 0.685, (length, span)
    params = BirdRigParams(**species.rig)
    assert params.neck_length <= params.head_size


def _part_mesh(rig, name):
    import numpy as np
    import trimesh

    s = rig.part(name)
    keep = np.all((rig.faces >= s.start) & (rig.faces < s.stop), axis=1)
    return trimesh.Trimesh(rig.points[s], rig.faces[keep] - s.start, process=False)


def _pieces_across(mesh, z: float) -> int:
    """Separate pieces of the wing that the plane at span ``z`` cuts (chordwise intervals of the section)."""
    import trimesh

    segments = trimesh.intersections.mesh_plane(mesh, [0.0, 0.0, 1.0], [0.0, 0.0, z])
    pieces, end = 0, -float("inf")
    for lo, hi in sorted((min(a[0], b[0]), max(a[0], b[0])) for a, b in segments):
        pieces += lo > end + 1e-4
        end = max(end, hi)
    return pieces


def test_the_jackdaw_wing_has_separated_primaries_and_the_starlings_is_pointed():
    """Across the outer hand a jackdaw's wing is 4-6 separate feathers (the slotted 'fingers'), skinned to the
    wrist; a starling's is one pointed, triangular plate. Both rigs are closed, consistently wound, skinned."""
    import numpy as np

    from cbil_taichi.config import load_species
    from cbil_taichi.shot import build_rig

    counts, chords = {}, {}
    for name in ("jackdaw", "starling"):
        rig = build_rig(load_species(name))
        for part, _, _ in rig.parts:
            mesh = _part_mesh(rig, part)
            assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, (name, part)
            assert all(body.volume > 0 for body in mesh.split(only_watertight=False)), (name, part)
        np.testing.assert_allclose(rig.skin_weights.sum(axis=1), 1.0, atol=1e-6)
        wing = _part_mesh(rig, "wing_r")
        tip = wing.vertices[:, 2].max()
        counts[name] = max(_pieces_across(wing, f * tip) for f in np.linspace(0.85, 0.97, 7))
        assert _pieces_across(wing, 0.5 * tip) == 1, name  # the arm is one surface

        def chord(f):
            near = np.abs(wing.vertices[:, 2] - f * tip) < 0.02
            return np.ptp(wing.vertices[near, 0])
        chords[name] = chord(0.92) / chord(0.2)
        if name == "jackdaw":  # the feathers beyond the hand's end follow the wrist alone
            s = rig.part("wing_r")
            wrist = [i for i, n in enumerate(rig.joint_names) if n.endswith("wrist_r")][0]
            outer = rig.points[s, 2] > 0.9 * tip
            main = rig.skin_weights[s][outer].max(axis=1)
            assert np.all(rig.skin_indices[s][outer][np.arange(outer.sum()), rig.skin_weights[s][outer].argmax(axis=1)]
                          == wrist) and np.all(main > 0.999)
    assert 4 <= counts["jackdaw"] <= 6 and counts["starling"] == 1, counts
    assert chords["starling"] < 0.4 < 0.6 < chords["jackdaw"], chords  # pointed against broad and fingered


def test_the_starling_rig_has_a_starlings_size_short_square_tail_and_long_bill():
    """19-22 cm from bill to tail and 37-42 cm across (Collins Bird Guide), a tail a little over half the
    jackdaw's (relative to the body), a bill twice as long."""
    import numpy as np

    from cbil_taichi.config import load_species
    from cbil_taichi.rigs.bird import BirdRigParams
    from cbil_taichi.shot import build_rig

    species = load_species("starling")
    rig = build_rig(species)
    pts = rig.points * species.body_length
    wings = np.concatenate([pts[a:b] for name, a, b in rig.parts if name.startswith("wing")])
    length, span = np.ptp(pts[:, 0]), np.ptp(wings[:, 2])
    assert 0.19 <= length <= 0.22 and 0.37 <= span <= 0.42, (length, span)
    starling, jackdaw = BirdRigParams(**species.rig), BirdRigParams(**load_species("jackdaw").rig)
    assert starling.tail_length < 0.6 * jackdaw.tail_length and starling.beak_length >= 2 * jackdaw.beak_length
    assert starling.primaries == 0 and jackdaw.primaries == 5
    tail = rig.points[rig.part("tail")]
    rear = tail[:, 0] < tail[:, 0].min() + 1e-6
    assert np.ptp(tail[rear, 2]) > 0.9 * starling.tail_width  # the tip is cut straight across: square


def test_bad_bird_wing_fields_name_themselves():
    from cbil_taichi.rigs.bird import BirdRigParams

    for field, value in (("primaries", 2), ("primaries", 4.0), ("tip_chord", 0.0), ("slot_depth", 0.9),
                         ("wing_sweep", -0.1)):
        with pytest.raises(ValueError, match=rf"^{field} = "):
            BirdRigParams(**{field: value})

"""Reference scenes (cbil_taichi.video.reference): framing, "any"-coverage rendering, aligned clips, bad input."""

import dataclasses

import cv2
import numpy as np
import pytest

from cbil_taichi.config import CageConfig, SimConfig, load_species
from cbil_taichi.errors import UserError
from cbil_taichi.render import PinholeCamera, SilhouetteRenderer, TopDownCamera
from cbil_taichi.render.supersample import SupersampledRenderer
from cbil_taichi.sim.orientation import quat_from_angles_np
from cbil_taichi.video.scene import ReferenceScene, builtin_scenes, load_scene
from cbil_taichi.render.scene_renderer import make_scene_renderer, scene_camera, silhouette_centroid_bl
from cbil_taichi.video.reference import reference_clips, reference_windows
from cbil_taichi.video.segment import resize_keep_aspect

VIDEO_FPS = 28.07  # test_B.avi; its trajectory file says 28


@pytest.fixture(scope="module")
def scene():
    return load_scene("zebrafish_tank")


# -- scene and species ----------------------------------------------------------------------------------


def test_builtin_scene_and_species(scene):
    assert "zebrafish_tank" in builtin_scenes()
    assert scene.fish == 8 and scene.res == 64 and scene.frame_size == (1160, 938)
    species = load_species("zebrafish")
    assert 0.035 <= species.body_length <= 0.04
    assert species.min_speed < species.max_speed
    assert species.max_yaw_deg >= 11.8  # the 95th percentile of test_B's turning rates per 1/30 s step
    assert 0 < species.preferred_depth < scene.cage.depth
    # the cage is the tank: its size in body lengths is the tank's in the video
    x0, y0, x1, y1 = scene.tank_px
    assert scene.cage.width / species.body_length == pytest.approx((x1 - x0) / scene.body_length_px, rel=1e-3)
    assert scene.cage.length / species.body_length == pytest.approx((y1 - y0) / scene.body_length_px, rel=1e-3)
    assert scene.fish_px == pytest.approx(58 * 64 / 1160)


def test_scene_camera_maps_the_tank_like_the_letterbox(scene):
    cam = scene_camera(scene)
    hx, _, hz = scene.cage.half_extents
    y = -scene.species_config.preferred_depth
    corners = np.array([[-hx, y, -hz], [hx, y, hz]])
    uv, front = cam.project(corners)
    assert front.all()
    x0, y0, x1, y1 = scene.tank_px
    np.testing.assert_allclose(uv, scene.px_to_image([[x0, y0], [x1, y1]]), atol=1e-6)
    # the letterbox of a mask of the tank lights exactly the clip pixels the projected tank box touches
    w, h = scene.frame_size
    mask = np.zeros((h, w), bool)
    mask[int(y0):int(y1), int(x0):int(x1)] = True
    small = resize_keep_aspect(mask, scene.res)[0]
    rows, cols = np.flatnonzero(small.any(axis=1)), np.flatnonzero(small.any(axis=0))
    (u0, v0), (u1, v1) = uv
    assert (cols[0], cols[-1]) == (int(np.floor(u0)), int(np.ceil(u1)) - 1)
    assert (rows[0], rows[-1]) == (int(np.floor(v0)), int(np.ceil(v1)) - 1)
    # a point of the video lands where the letterbox puts it
    for px in ([500.0, 300.0], [100.5, 800.25], [940.0, 20.0]):
        world = scene.px_to_world(np.array(px))
        np.testing.assert_allclose(cam.project(world)[0], scene.px_to_image(np.array(px)), atol=1e-6)


def test_scene_validation_names_the_field(scene):
    cases = {"fish": dict(fish=0), "res": dict(res=3), "tank_px": dict(tank_px=(0, 0, 2000, 900)),
             "frame_size": dict(frame_size=(0, 5)), "body_length_px": dict(body_length_px=-1.0),
             "grow_px": dict(grow_px=2.0), "supersample": dict(supersample=0), "species": dict(species="nosuch"),
             "cage": dict(cage=CageConfig(shape="box", width=1.5, length=0.578, depth=0.5))}
    for field, change in cases.items():
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(scene, **change)


def test_load_scene_bad_input(tmp_path):
    with pytest.raises(UserError, match="unknown scene"):
        load_scene("no_such_scene")
    with pytest.raises(UserError, match="does not exist"):
        load_scene(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text('[scene]\nname = "x"\nspecies = "zebrafish"\nfish = 3\nframe_size = [100, 100]\n'
                   'tank_px = [0, 0, 100, 100]\nbody_length_px = 10\ncolour = 1\n')
    with pytest.raises(UserError, match="colour"):
        load_scene(bad)
    good = tmp_path / "good.toml"
    good.write_text('[scene]\nname = "x"\nspecies = "zebrafish"\nfish = 3\nframe_size = [250, 160]\n'
                    'tank_px = [0, 0, 200, 150]\nbody_length_px = 10\n[cage]\nshape = "box"\ndepth = 0.5\n')
    s = load_scene(good)
    assert s.cage.width == pytest.approx(20 * 0.037) and s.cage.length == pytest.approx(15 * 0.037)


# -- rendering --------------------------------------------------------------------------------------------


def _fish(n, rng, extent=1.6):
    pos = np.stack([rng.uniform(-extent, extent, n), rng.uniform(-0.3, -0.1, n), rng.uniform(-extent, extent, n)], 1)
    quat = quat_from_angles_np(rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.2, 0.2, n))
    return pos[None], quat[None]


def test_any_coverage_contains_point_samples_of_a_finer_grid():
    """Orthographic: exact coverage >= any-pooled point samples of an 8x finer render, and close to it."""
    cam = TopDownCamera((0.0, 0.0), 4.0, 4.0, eye_y=1.0)
    rng = np.random.default_rng(3)
    pos, quat = _fish(12, rng)
    fine = SilhouetteRenderer(1, 16, cam, width=256, height=256, min_width_px=0.0)
    pooled = fine.render_arrays(pos, quat, 0.15)[0].reshape(32, 8, 32, 8).any(axis=(1, 3))
    any_r = SupersampledRenderer(1, 16, cam, width=32, height=32, factor=8, min_width_px=0.0)
    exact = any_r.render_arrays(pos, quat, 0.15)[0]
    assert np.all(exact >= pooled)
    assert exact.sum() <= 1.25 * pooled.sum()
    point = SilhouetteRenderer(1, 16, cam, width=32, height=32, min_width_px=0.0).render_arrays(pos, quat, 0.15)[0]
    assert np.all(exact >= point) and exact.sum() > 1.3 * point.sum()


def test_sampled_coverage_equals_pooled_fine_render_for_a_pinhole():
    cam = PinholeCamera((0.0, 0.5, -4.0), (0.0, -0.2, 0.0), fov_deg=60.0)
    rng = np.random.default_rng(5)
    pos, quat = _fish(10, rng, extent=1.0)
    fine = SilhouetteRenderer(1, 16, cam, width=128, height=128, min_width_px=0.0)
    pooled = fine.render_arrays(pos, quat, 0.3)[0].reshape(32, 4, 32, 4).any(axis=(1, 3))
    sampled = SupersampledRenderer(1, 16, cam, width=32, height=32, factor=4, min_width_px=0.0)
    got = sampled.render_arrays(pos, quat, 0.3)[0]
    # identical up to the centre-pixel guarantee (the coarse pixel of each fish's centre is always lit)
    assert np.sum(got != pooled) <= 3 and np.all(got >= pooled)


def test_scene_renderer_draws_a_school_inside_the_tank(scene):
    from cbil_taichi.controllers.boids import BoidsController
    from cbil_taichi.sim.school import School

    school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=4, seed=1))
    school.reset(1)
    controller = BoidsController()
    controller.bind(school)
    renderer = make_scene_renderer(scene, 4, scene.fish)
    for _ in range(10):
        school.step(controller.act(school))
        frames = renderer.render_school(school)
    assert frames.shape == (4, 64, 64) and frames.dtype == bool
    u0, v0, u1, v1 = scene.tank_image_box
    v, u = np.nonzero(frames.any(axis=0))
    assert u.min() >= int(u0) and u.max() < np.ceil(u1) and v.min() >= int(v0) and v.max() < np.ceil(v1)
    share = frames.mean(axis=(1, 2))
    assert np.all(share > 0.003) and np.all(share < 0.02)  # 8 fish of ~3 px: about 1 % of the frame


def test_a_school_drawn_from_its_own_tracks_looks_as_rendered(scene, tmp_path):
    """Imitation compares rendered schools with recordings drawn from their tracks: the two paths must draw
    one school alike (the tracks' path knows no pitch and takes headings from the motion, so not exactly)."""
    from cbil_taichi.controllers.registry import rule_controller
    from cbil_taichi.sim.school import School
    from cbil_taichi.video.reference import draw_track_frames

    school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, seed=0, mode="animation"))
    school.reset(0)
    controller = rule_controller("boids", length_scale=0.037)
    controller.bind(school)
    renderer = make_scene_renderer(scene, 1, scene.fish)
    positions, rendered = [], []
    for _ in range(40):
        school.step(controller.act(school))
        positions.append(school.pos.to_numpy())
        rendered.append(renderer.render_school(school)[0].copy())
    positions, rendered = np.array(positions), np.array(rendered)
    track = tmp_path / "school.npy"
    px = scene.world_to_px(positions)
    world = scene.px_to_world(px + 0.5)  # the inverse, at the depth tracks are drawn at
    np.testing.assert_allclose(world[..., [0, 2]], positions[..., [0, 2]], atol=1e-5)
    np.save(track, px)
    drawn, fps = draw_track_frames(track, scene, fps=30.0)
    assert fps == 30.0 and drawn.shape == rendered.shape

    def iou(a, b):
        return (a & b).sum() / (a | b).sum()

    assert iou(drawn[5:], rendered[5:]) > 0.7  # 0.79 when written; the first frames lack a heading history
    assert iou(drawn[5:], rendered[5:, :, ::-1]) < 0.3  # mirrored: the check sees where the fish are


def test_silhouette_centroid_sits_ahead_of_the_body_centre(scene):
    c = silhouette_centroid_bl(scene.rig_params)
    assert 0.05 < c < 0.15  # the head end is the wide end


# -- reference clips on test_B ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def test_b(shared_data, scene):
    folder = shared_data / "idtrackerai_zebrafish8"
    kw = dict(T=10, stride=10, test_fraction=0.2, max_frames=160)
    video = reference_windows(folder / "test_B.avi", scene, **kw)
    tracks = reference_windows(folder / "test_trajectories_idtrackerai.npy", scene, fps=VIDEO_FPS, **kw)
    return video, tracks


def _centroids(clips):
    v, u = np.mgrid[0:clips.shape[2], 0:clips.shape[3]] + 0.5
    mass = clips.sum(axis=1).astype(float)
    total = mass.sum(axis=(1, 2))
    return np.stack([(mass * u).sum(axis=(1, 2)) / total, (mass * v).sum(axis=(1, 2)) / total], axis=1)


def test_video_and_tracks_clips_align(test_b):
    video, tracks = test_b
    assert video.kind == "video" and tracks.kind == "tracks"
    assert video.clips.clips.shape == tracks.clips.clips.shape and video.clips.num_clips >= 10
    np.testing.assert_array_equal(video.starts, tracks.starts)
    np.testing.assert_array_equal(video.clips.split, tracks.clips.split)
    vc, tc = video.clips.clips, tracks.clips.clips
    d = np.abs(_centroids(tc) - _centroids(vc))
    assert np.median(d) < 0.5 and np.percentile(d, 95) < 1.0, d
    ratio = tc.mean(axis=(1, 2, 3)) / vc.mean(axis=(1, 2, 3))
    assert np.all((ratio > 1 / 1.3) & (ratio < 1.3)), ratio
    assert 0.9 < tc.mean() / vc.mean() < 1.1
    inter = (video.frames & tracks.frames).sum(axis=(1, 2))
    union = (video.frames | tracks.frames).sum(axis=(1, 2))
    assert np.mean(inter / np.maximum(union, 1)) > 0.65


def test_windows_expose_start_frames_and_pairs(test_b):
    video, _ = test_b
    cs = video.clips
    assert cs.fps == 30.0 and set(np.unique(cs.split)) == {0, 1}
    for block in (0, 1):
        s = video.starts[cs.split == block]
        assert np.all(np.diff(s) == 10)  # stride 10: consecutive, in time order
    assert np.all(np.diff(video.source_starts) > 0)
    pairs = video.consecutive_pairs()
    assert len(pairs) == cs.num_clips - 2  # one pair fewer per time block
    assert np.all(video.starts[pairs[:, 1]] == video.starts[pairs[:, 0]] + 10)
    assert np.all(cs.split[pairs[:, 0]] == cs.split[pairs[:, 1]])
    # the frames of a clip are the letterboxed frames it names
    k = 3
    np.testing.assert_array_equal(cs.clips[k, 0], video.frames[video.source_starts[k]])


def test_reference_clips_returns_the_clipset(shared_data, scene):
    path = shared_data / "idtrackerai_zebrafish8" / "test_trajectories_idtrackerai.npy"
    cs = reference_clips(path, scene, max_frames=60)
    assert cs.clips.shape[1:] == (10, 64, 64) and cs.num_clips == 6  # 60 frames at 28.07 fps: 5 train + 1 test
    assert set(cs.source) == {"test_trajectories_idtrackerai.npy"}


# -- bad input --------------------------------------------------------------------------------------------


def _write_video(path, frames, fps=25.0):
    h, w = frames.shape[1:]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), False)
    for f in frames:
        out.write(f)
    out.release()


def test_bad_references(tmp_path, scene):
    with pytest.raises(UserError, match="does not exist"):
        reference_clips(tmp_path / "missing.avi", scene)
    (tmp_path / "notes.doc").write_text("hello")
    with pytest.raises(UserError, match="unknown reference format"):
        reference_clips(tmp_path / "notes.doc", scene)
    (tmp_path / "notes.txt").write_text("hello")   # .txt is read as idTracker tracks, and refused as such
    with pytest.raises(UserError, match="idTracker header"):
        reference_clips(tmp_path / "notes.txt", scene)
    (tmp_path / "empty.avi").write_bytes(b"")
    with pytest.raises(UserError, match="empty"):
        reference_clips(tmp_path / "empty.avi", scene)
    small = tmp_path / "small.avi"
    _write_video(small, np.full((12, 48, 64), 128, np.uint8))
    with pytest.raises(UserError, match="64x48 but scene 'zebrafish_tank' frames a 1160x938"):
        reference_clips(small, scene)
    still = tmp_path / "still.avi"
    _write_video(still, np.full((12, scene.frame_size[1], scene.frame_size[0]), 128, np.uint8))
    with pytest.raises(UserError, match="no foreground"):
        reference_clips(still, scene)
    nan = tmp_path / "nan.npy"
    np.save(nan, np.full((40, 3, 2), np.nan))
    with pytest.raises(UserError, match="no tracked positions"):
        reference_clips(nan, scene)
    outside = tmp_path / "outside.npy"
    np.save(outside, np.full((40, 3, 2), -5000.0))
    with pytest.raises(UserError, match="zero foreground"):
        reference_clips(outside, scene)
    short = tmp_path / "short.npy"
    np.save(short, np.full((5, 3, 2), 400.0))
    with pytest.raises(UserError, match="only 5 frames"):
        reference_clips(short, scene)
    inside = tmp_path / "inside.npy"
    np.save(inside, 400.0 + np.cumsum(np.ones((40, 3, 2)), axis=0))
    with pytest.raises(UserError, match=r"\(10, 64, 64\).*\(8, 32, 32\)"):
        reference_clips(inside, scene, clip_shape=(8, 32, 32))
    assert reference_clips(inside, scene, clip_shape=(10, 64, 64)).num_clips >= 1


def test_symmetric_copies_map_the_square_tank_onto_itself():
    """The zebrafish tank is square: its 8 symmetries (flips and quarter turns about the tank's centre)
    move a fish pixel to 8 different places and leave the tank's box where it is."""
    from cbil_taichi.video.scene import load_scene
    from cbil_taichi.video.symmetry import symmetric_copies

    scene = load_scene("zebrafish_tank")
    assert scene.symmetry == "d4"
    clip = np.zeros((1, 1, 64, 64), bool)
    clip[0, 0, 10, 20] = True
    copies = symmetric_copies(clip, scene)
    assert len(copies) == 8 and np.array_equal(copies[0], clip)
    assert len({tuple(np.argwhere(c[0, 0])[0]) for c in copies}) == 8
    u0, v0, u1, v1 = scene.tank_image_box
    box = np.zeros((1, 1, 64, 64), bool)
    box[0, 0, int(np.ceil(v0)):int(v1), int(np.ceil(u0)):int(u1)] = True
    assert all(np.array_equal(c, box) for c in symmetric_copies(box, scene))
    import dataclasses

    assert len(symmetric_copies(clip, dataclasses.replace(scene, symmetry="none"))) == 1
    with pytest.raises(ValueError, match="symmetry"):
        dataclasses.replace(scene, symmetry="spin")


def test_builtin_scenes_are_scenes_not_the_reports_tables():
    from cbil_taichi.video.scene import REPORT_TABLES, builtin_scenes, load_scene

    names = builtin_scenes()
    assert "zebrafish_ring" in names and not set(REPORT_TABLES) & set(names)
    for name in names:
        assert load_scene(name).name == name

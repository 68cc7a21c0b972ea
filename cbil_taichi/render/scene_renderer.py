"""A school drawn in a reference scene's framing and look (:class:`cbil_taichi.video.scene.ReferenceScene`).

:func:`scene_camera` is a :class:`~cbil_taichi.render.cameras.TopDownCamera` whose world -> pixel map equals
recording pixel -> letterbox pixel (x and y scaled separately, like ``cv2.resize`` to the rounded size), so the
tank lands in the same clip pixels and one body length spans ``body_length_px`` recording pixels' worth of
clip pixels. :func:`make_scene_renderer` lights every clip pixel that a fish meets anywhere (its square grown by
``grow_px``), the rendered twin of the ``"any"`` letterbox rule
(:class:`~cbil_taichi.render.supersample.SupersampledRenderer`), with the scene's ``rig`` overrides on the
species' body (segmentation blurs and closes blobs: they are wider than the fish). Plain point sampling at the
pixel centres (:class:`~cbil_taichi.render.silhouette.SilhouetteRenderer`) draws the fish of test_B at 0.6 of the
video's foreground; the scene renderer at 1.0 (docs/reference_scene.md). Trackers report blob centroids, so a
fish drawn from tracks is moved back along its heading until its silhouette's centroid is on the tracked point
(:func:`silhouette_centroid_bl`).

To render a school for training (one call per simulation step for all environments)::

    scene = load_scene("zebrafish_tank")
    school = School(scene.species_config, scene.cage, SimConfig(num_agents=scene.fish, num_envs=16))
    renderer = make_scene_renderer(scene, num_envs=16, max_agents=scene.fish)
    frames = renderer.render_school(school)          # bool [16, res, res]
"""

from __future__ import annotations

import numpy as np


def scene_camera(scene):
    """The orthographic top view that films ``scene.cage`` as the recording framed its tank.

    World (X, Z) -> clip pixel (u, v) equals recording pixel -> letterbox pixel: X = (x - cx) m, Z = (y - cy) m
    with (cx, cy) the tank centre in the recording and m = :attr:`ReferenceScene.metres_per_px`.
    """
    from .cameras import TopDownCamera

    sx, sy, ox, oy = scene.letterbox
    m = scene.metres_per_px
    cx, cy = scene.tank_center_px
    res = scene.res
    # TopDownCamera: u = res / 2 + (X - centre_x) res / extent_x, and u must be (X / m + cx) sx + ox
    extent_x, extent_z = res * m / sx, res * m / sy
    centre_x = (0.5 * res - cx * sx - ox) * m / sx
    centre_z = (0.5 * res - cy * sy - oy) * m / sy
    return TopDownCamera(center=(centre_x, centre_z), extent_x=extent_x, extent_z=extent_z, width=res, height=res,
                         eye_y=1.0)


def make_scene_renderer(scene, num_envs: int, max_agents: int):
    """A renderer of ``num_envs`` frames of up to ``max_agents`` fish in the scene's framing and look.

    It draws the species' rig (``[rig]`` of its .toml) at ``scene.supersample`` x ``scene.res`` and any-pools
    to ``res`` (:class:`~cbil_taichi.render.supersample.SupersampledRenderer`; a plain
    :class:`~cbil_taichi.render.silhouette.SilhouetteRenderer` when ``supersample`` is 1). Use
    ``.render_school(school)`` -> bool [E, res, res] once per step; needs :func:`cbil_taichi.runtime.init_taichi`.
    """
    rig = scene.rig_params
    camera = scene_camera(scene)
    min_width = max(1.0, scene.min_width_px * scene.letterbox[0] * scene.supersample)
    if scene.supersample == 1:
        from .silhouette import SilhouetteRenderer

        return SilhouetteRenderer(num_envs, max_agents, camera, width=scene.res, height=scene.res, rig=rig,
                                  min_width_px=min_width)
    from .supersample import SupersampledRenderer

    return SupersampledRenderer(num_envs, max_agents, camera, width=scene.res, height=scene.res,
                                factor=scene.supersample, grow_px=scene.grow_px, rig=rig, min_width_px=min_width)


def silhouette_centroid_bl(rig=None) -> float:
    """Where the top-view silhouette's area centroid sits along the body, body lengths ahead of the body
    centre (the point the simulator calls the fish's position). Trackers report blob centroids, so
    :func:`draw_track_frames` moves each drawn fish back by this much."""
    from .body import build_body_model

    model = build_body_model(rig=rig) if rig is not None else build_body_model()
    x = np.linspace(-0.6, 0.6, 1201)
    z = np.linspace(-0.3, 0.3, 601)
    xx, zz = np.meshgrid(x, z)
    inside = np.zeros(xx.shape, bool)
    for xk, (a, _, c) in zip(model.x, model.semi):
        inside |= ((xx - xk) / a) ** 2 + (zz / c) ** 2 <= 1.0
    return float(xx[inside].mean())


class RendererPool:
    """Renderers kept for reuse, one per look and capacity (a power of two, at least 8 agents): a renderer's
    Taichi fields are never freed, so code that draws many recordings makes each renderer once. Its owner is
    whoever holds the pool (:data:`cbil_taichi.video.reference.TRACK_RENDERERS`, render/tracks.py's)."""

    def __init__(self):
        self._renderers: dict = {}

    def get(self, look, agents: int, make, camera):
        """The renderer of ``look`` (any hashable description of how it draws) for at least ``agents`` agents,
        made by ``make(capacity)`` the first time, with ``camera`` set."""
        cap = 8
        while cap < agents:
            cap *= 2
        renderer = self._renderers.get((look, cap))
        if renderer is None:
            renderer = self._renderers[(look, cap)] = make(cap)
        renderer.set_camera(camera)
        return renderer

    def for_scene(self, scene, agents: int, num_envs: int = 32):
        """A renderer of ``num_envs`` frames in ``scene``'s look and framing (:func:`make_scene_renderer`)."""
        look = (scene.species, scene.res, scene.supersample, scene.grow_px, scene.min_width_px,
                tuple(sorted(scene.rig.items())), num_envs)
        return self.get(look, agents, lambda cap: make_scene_renderer(scene, num_envs, cap), scene_camera(scene))

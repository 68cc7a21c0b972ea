"""Draw real fish tracks (2D or 3D positions, no video) as silhouettes with the same renderer.

Tracks are arrays ``positions [F, N, D]`` (NaN = missing). Fish are drawn where they were measured;
orientation comes from the velocity (the slope of a NaN-aware, Gaussian-weighted local quadratic fit
over ``smooth_s`` seconds, unbiased at the track ends and next to gaps), a fish slower than
``min_speed_bl`` body lengths per second keeps its last heading (frames before its first move take
its first heading); the swim phase integrates the Bainbridge tail-beat frequency of its speed
(:func:`cbil_taichi.rigs.swim.swim_phase`), the amplitude ramps with speed and the body bends into
turns like the simulator's fish.

2D tracks (``D = 2``, top-view pixels or metres: the units only have to match ``body_length``) are
placed in the horizontal XZ plane at y = 0, track x -> world x and track y -> world z, so the
automatic :class:`TopDownCamera` (columns follow x, rows follow y) shows them the way the original
top-view video did. 3D tracks are world metres (+Y up). Without a camera the view frames the
tracks' horizontal extent, square, with a margin.
"""

import math

import numpy as np

from ..rigs.swim import SwimParams, swim_phase
from ..sim.orientation import quat_from_angles_np
from .cameras import TopDownCamera
from .scene_renderer import RendererPool

TRACK_RENDERERS = RendererPool()
"""The renderers :func:`render_tracks` draws with when given none (this module owns them)."""
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _lift(positions) -> np.ndarray:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim == 2:
        pos = pos[:, None, :]
    if pos.ndim != 3 or pos.shape[-1] not in (2, 3):
        raise ValueError(f"track positions must be [F, N, 2] or [F, N, 3], got shape {pos.shape}")
    if pos.shape[-1] == 2:
        pos = np.stack([pos[..., 0], np.zeros(pos.shape[:2]), pos[..., 1]], axis=-1)
    return pos


def _body_lengths(body_length, n: int) -> np.ndarray:
    bl = np.broadcast_to(np.asarray(body_length, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(bl) & (bl > 0)):
        raise ValueError(f"body_length must be positive, got {body_length!r}")
    return bl


def _velocity(values: np.ndarray, mask: np.ndarray, sigma: float) -> np.ndarray:
    """Velocity per frame [F, N, D] of positions [F, N, D]: the slope at each frame of a local quadratic
    fit with Gaussian weights (``sigma`` frames) over the valid samples (NaN-aware; unbiased for
    constant-velocity and constant-acceleration motion, also at the ends and next to gaps)."""
    f = len(values)
    sigma = max(float(sigma), 1.0)
    radius = max(2, int(math.ceil(3.0 * sigma)))
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    w = mask.astype(np.float64)
    v = np.where(mask[..., None], values, 0.0)
    wp = np.pad(w, [(radius, radius), (0, 0)])
    vp = np.pad(v, [(radius, radius), (0, 0), (0, 0)])
    s = np.zeros((5,) + w.shape)          # sum of weight * tau^k, k = 0..4
    t = np.zeros((3,) + values.shape)     # sum of weight * tau^k * p, k = 0..2
    for j, tau in enumerate(offsets):
        wk = kernel[j] * wp[j:j + f]
        for k in range(5):
            s[k] += wk * tau ** k
        for k in range(3):
            t[k] += (wk * tau ** k)[..., None] * vp[j:j + f]
    m = np.stack([np.stack([s[i + j] for j in range(3)], -1) for i in range(3)], -2)  # [F, N, 3, 3]
    ridge = 1e-6 * (s[0] + 1.0)  # keeps isolated samples (no valid neighbour in the window) solvable
    m[..., 0, 0] += ridge
    m[..., 1, 1] += ridge
    m[..., 2, 2] += ridge
    coef = np.linalg.solve(m, np.moveaxis(t, 0, -2))  # [F, N, 3, D]: a, b, c of a + b tau + c tau^2
    return np.where(mask[..., None], coef[..., 1, :], np.nan)


def _fill_along_time(values: np.ndarray, known: np.ndarray, default: float) -> np.ndarray:
    """Forward-fill values [F, N] where ``known`` is False, back-filling leading gaps; ``default`` if never known."""
    f, n = values.shape
    idx = np.where(known, np.arange(f)[:, None], -1)
    np.maximum.accumulate(idx, axis=0, out=idx)
    first = np.argmax(known, axis=0)
    idx = np.where(idx < 0, first[None, :], idx)
    out = np.take_along_axis(values, idx, axis=0)
    return np.where(known.any(axis=0)[None, :], out, default)


def track_poses(positions, fps: float, body_length, smooth_s: float = 0.2, min_speed_bl: float = 0.05,
                swim: SwimParams = SwimParams()) -> dict[str, np.ndarray]:
    """Poses for the renderer from tracks [F, N, D]: positions [F, N, 3] (2D lifted to XZ), quats
    [F, N, 4], speeds [F, N], turn_rates [F, N], phases [F, N], valid [F, N] and body_lengths [N]."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    pos = _lift(positions)
    f, n, _ = pos.shape
    bl = _body_lengths(body_length, n)
    valid = np.all(np.isfinite(pos), axis=-1)
    vel = _velocity(pos, valid, smooth_s * fps) * fps if f > 1 else np.full_like(pos, np.nan)
    speed = np.linalg.norm(vel, axis=-1)
    moving = np.isfinite(speed) & (speed > min_speed_bl * bl[None, :])
    with np.errstate(invalid="ignore"):
        yaw = np.arctan2(-vel[..., 2], vel[..., 0])
        pitch = np.arctan2(vel[..., 1], np.hypot(vel[..., 0], vel[..., 2]))
    yaw = _fill_along_time(np.where(moving, yaw, 0.0), moving, 0.0)
    pitch = _fill_along_time(np.where(moving, pitch, 0.0), moving, 0.0)
    speed = np.where(np.isfinite(speed), speed, 0.0)
    if f > 1:
        turn = np.gradient(np.unwrap(yaw, axis=0), 1.0 / fps, axis=0)
    else:
        turn = np.zeros_like(yaw)
    offsets = 2.0 * np.pi * ((np.arange(n) * _GOLDEN) % 1.0)  # fish do not beat in unison
    phases = swim_phase(speed, bl, fps, offsets, swim)
    return {"positions": np.where(valid[..., None], pos, np.nan), "quats": quat_from_angles_np(yaw, pitch),
            "speeds": speed, "turn_rates": turn, "phases": phases, "valid": valid, "body_lengths": bl}


def track_camera(positions, body_length, res: int = 64, margin_bl: float = 1.0,
                 margin_fraction: float = 0.05) -> TopDownCamera:
    """Square top view framing the tracks' horizontal extent plus max(margin_bl body lengths,
    margin_fraction of the extent) on each side."""
    pos = _lift(positions)
    bl = float(np.max(_body_lengths(body_length, pos.shape[1])))
    finite = pos[np.all(np.isfinite(pos), axis=-1)]
    if len(finite) == 0:
        return TopDownCamera(center=(0.0, 0.0), extent_x=4 * bl, extent_z=4 * bl, width=res, height=res)
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    side = max(hi[0] - lo[0], hi[2] - lo[2])
    side += 2.0 * max(margin_bl * bl, margin_fraction * side)
    return TopDownCamera(center=(0.5 * (lo[0] + hi[0]), 0.5 * (lo[2] + hi[2])), extent_x=side, extent_z=side,
                         width=res, height=res, eye_y=float(hi[1]) + 10.0 * bl)


def _renderer(n: int, res: int, camera):
    from .silhouette import SilhouetteRenderer

    return TRACK_RENDERERS.get(("silhouette", res), n,
                               lambda cap: SilhouetteRenderer(64, cap, camera, width=res, height=res), camera)


def render_tracks(positions, fps: float, body_length, camera=None, res: int = 64, smooth_s: float = 0.2,
                  min_speed_bl: float = 0.05, renderer=None) -> np.ndarray:
    """Silhouette frames bool [F, res, res] of tracks [F, N, D] (D = 2 top view, D = 3 metres; NaN =
    missing), drawn with a :class:`SilhouetteRenderer` (cached per size; pass ``renderer`` to reuse
    your own, whose resolution then wins). ``camera`` defaults to :func:`track_camera`."""
    poses = track_poses(positions, fps, body_length, smooth_s, min_speed_bl)
    if camera is None:
        camera = track_camera(positions, body_length, res)
    if renderer is None:
        renderer = _renderer(poses["positions"].shape[1], res, camera)
    else:
        renderer.set_camera(camera)
    return renderer.render_sequence(poses["positions"], poses["quats"], poses["body_lengths"],
                                    phases=poses["phases"], turn_rates=poses["turn_rates"],
                                    valid=poses["valid"], speeds=poses["speeds"])

"""Run a controller on a School and record an AnimationCache."""

import numpy as np

from .cache import AnimationCache
from .controllers.base import Controller


def record(school, controller: Controller, seconds: float, fps: float | None = None,
           env: int = 0, preroll_seconds: float = 0.0, progress=None,
           extra_points: dict | None = None) -> AnimationCache:
    """Step ``school`` under ``controller`` and record environment ``env`` as an AnimationCache.

    The school is stepped at its own dt; frames are sampled at ``fps`` (default 1 / dt), linearly
    interpolating positions and normalised-lerping orientations between steps. ``preroll_seconds``
    are simulated first and not recorded (lets a school settle before the shot starts).
    ``extra_points`` maps a name to a callable run after every step that returns [M, 3] points
    (food, say), recorded into ``cache.extra_points``. Call ``school.reset`` first.
    """
    return record_lockstep([(school, controller, extra_points)], seconds, fps=fps, env=env,
                           preroll_seconds=preroll_seconds, progress=progress)[0]


def record_lockstep(runs, seconds: float, fps: float | None = None, env: int = 0, preroll_seconds: float = 0.0,
                    progress=None, after_step=None) -> list[AnimationCache]:
    """``record`` for several Schools stepped together (a shot's groups): ``runs`` is a list of (school,
    controller, extra_points or None), all schools at the same dt; each step steps every school in turn, then
    calls ``after_step()`` (also once before the first step: what one school sees of another is read there, so
    the order of the schools does not matter). Returns an AnimationCache per run, on the same frames."""
    if not runs:
        raise ValueError("record_lockstep needs at least one (school, controller, extra_points)")
    for school, _, _ in runs:
        if school.variation is None:
            raise RuntimeError("reset the school before recording")
    dt = runs[0][0].dt
    if any(abs(school.dt - dt) > 1e-12 for school, _, _ in runs):
        raise ValueError(f"schools recorded together need one dt, got {[school.dt for school, _, _ in runs]}")
    fps = 1.0 / dt if fps is None else float(fps)
    num_frames = max(1, int(round(seconds * fps)))  # frames 0 .. num_frames-1, as an editor counts them
    after_step = after_step or (lambda: None)
    for school, controller, _ in runs:
        controller.bind(school)
    after_step()

    def step() -> None:
        for school, controller, _ in runs:
            school.step(controller.act(school))
        after_step()

    for _ in range(int(round(preroll_seconds / dt))):
        step()

    num_steps = int(np.ceil((num_frames - 1) / (fps * dt) - 1e-9))
    keys = ("positions", "orientations", "speeds", "turn_rates")
    slices = [slice(env * school.agents_per_env, (env + 1) * school.agents_per_env) for school, _, _ in runs]
    steps = [{k: [] for k in keys} for _ in runs]
    points = [{k: [] for k in (extra or {})} for _, _, extra in runs]

    def grab():
        for (school, _, extra), sl, own, pts in zip(runs, slices, steps, points):
            state = school.state_numpy()
            for k in keys:
                own[k].append(state[k][sl])
            for k, sample in (extra or {}).items():
                pts[k].append(np.asarray(sample(), np.float32))

    grab()
    for n in range(num_steps):
        step()
        grab()
        if progress is not None:
            progress(n + 1, num_steps)
    # points jump (food is eaten and reappears): sample the nearest step, never interpolate
    nearest = np.minimum(np.round(np.arange(num_frames) / fps / dt).astype(int), num_steps)
    caches = []
    for (school, _, _), sl, own, pts in zip(runs, slices, steps, points):
        arrays = _resample({k: np.stack(v) for k, v in own.items()}, step_dt=dt, fps=fps, num_frames=num_frames)
        var = school.variation
        caches.append(AnimationCache(
            positions=arrays["positions"], orientations=arrays["orientations"],
            speeds=arrays["speeds"], turn_rates=arrays["turn_rates"],
            ids=np.arange(school.agents_per_env, dtype=np.int32),
            body_lengths=var.body_lengths[sl].copy(), colors=var.colors[sl].copy(),
            phase_offsets=var.phase_offsets[sl].copy(), fps=fps, species=school.species.name,
            extra_points={k: np.stack(v)[nearest] for k, v in pts.items()}))
    return caches


def _resample(arrays: dict, step_dt: float, fps: float, num_frames: int) -> dict:
    """Sample per-step arrays [S, ...] at frame times k / fps."""
    times = np.arange(num_frames) / fps / step_dt
    if np.allclose(times, np.round(times)):
        idx = np.round(times).astype(int)
        return {k: v[idx].astype(np.float32) for k, v in arrays.items()}
    lo = np.minimum(np.floor(times).astype(int), len(arrays["positions"]) - 1)
    hi = np.minimum(lo + 1, len(arrays["positions"]) - 1)
    w = (times - lo).astype(np.float32)
    out = {}
    for k, v in arrays.items():
        wk = w.reshape((-1,) + (1,) * (v.ndim - 1))
        if k == "orientations":
            a, b = v[lo], v[hi]
            b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)  # shortest arc
            q = (1 - wk) * a + wk * b
            out[k] = (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32)
        else:
            out[k] = ((1 - wk) * v[lo] + wk * v[hi]).astype(np.float32)
    return out

"""Does each segment of a shot do what it says: circling, streaming along a path, opening round a predator.

Checks on recorded positions [T, N, 3] (world metres, +Y up, the cage axis at x = z = 0) at ``fps``; the
reef-pass check (benchmarks/check_reef_pass.py) and the tests run them on shots and on controllers that must
fail them (a do-nothing controller, one that ignores the path, the predator response switched off).
"""

from __future__ import annotations

import numpy as np

from ..metrics.collective import nearest_neighbour_distance, polarisation

DIRECTION_SIGN = {"clockwise": -1, "counterclockwise": 1}
"""Sign of the angular momentum about the vertical (+Y) cage axis for each direction seen from above."""


def circling_fraction(positions, fps: float, direction: str, window_seconds: float = 5.0) -> float:
    """Fraction of fish circling ``direction`` over the last ``window_seconds`` of ``positions``: a fish counts
    when its angular momentum about the cage axis, summed over the window, has the direction's sign."""
    positions = np.asarray(positions, np.float64)
    frames = int(round(window_seconds * fps)) + 1
    if positions.ndim != 3 or positions.shape[-1] != 3 or len(positions) < frames:
        raise ValueError(f"need [T >= {frames}, N, 3] positions for a {window_seconds:g} s window "
                         f"at {fps:g} fps, got {positions.shape}")
    p = positions[-frames:]
    v = np.diff(p, axis=0)
    lz = p[1:, :, 2] * v[:, :, 0] - p[1:, :, 0] * v[:, :, 2]
    return float(np.mean(np.sign(lz.sum(axis=0)) == DIRECTION_SIGN[direction]))


def stream_statistics(positions, fps: float, body_length, path) -> dict:
    """Streaming along ``path`` (behaviour/paths.Path): the median polarisation over the frames and the median
    over frames of the fish's median distance to the path (m)."""
    positions = np.asarray(positions, np.float64)
    pol = polarisation(positions, fps, body_length)
    distance = np.array([np.median(path.distance(p)) for p in positions])
    return {"polarisation": float(np.nanmedian(pol)), "path_distance": float(np.median(distance))}


def predator_statistics(positions, fps: float, body_length, centres, radius: float, flight_distance: float,
                        alert_distance: float, recover_within_s: float = 5.0, tolerance: float = 0.2,
                        before_s: float = 2.0) -> dict:
    """A predator's pass through a school: ``centres`` [T, 3] its centre per frame, ``radius`` its surface.

    ``inside_share``: the largest share of fish within the flight distance of its surface in any frame. The pass
    lasts while any fish is within the alert distance; ``nn_before`` is the school's median nearest-neighbour
    distance (body lengths) over the ``before_s`` before it; ``opened`` whether its 1 s mean left the
    ``tolerance`` band round that during the pass; ``recovery_s`` the time after the pass until it is back in the
    band (inf if never); ``recovered`` whether that is within ``recover_within_s``, None when the school never
    opened (nothing to recover from: the check does not apply).
    """
    positions = np.asarray(positions, np.float64)
    d = np.linalg.norm(positions - np.asarray(centres, np.float64)[:, None, :], axis=2) - radius
    inside = (d < flight_distance).mean(axis=1)
    alerted = np.flatnonzero((d < alert_distance).any(axis=1))
    out = {"inside_share": float(inside.max()), "pass_start_s": None, "pass_end_s": None, "nn_before": None,
           "opened": None, "recovery_s": float("inf"), "recovered": False}
    if len(alerted) == 0:
        return out
    first, last = int(alerted[0]), int(alerted[-1])
    nn = np.median(nearest_neighbour_distance(positions, body_length), axis=1)
    window = max(1, int(round(fps)))
    padded = np.pad(nn, (window // 2, window - 1 - window // 2), mode="edge")  # no zeros pulled in at the ends
    smooth = np.convolve(padded, np.ones(window) / window, mode="valid")
    before = nn[max(0, first - int(round(before_s * fps))):first]
    out.update(pass_start_s=first / fps, pass_end_s=last / fps)
    if len(before) == 0:
        return out
    ref = float(np.median(before))
    opened = bool(np.any(np.abs(smooth[first:last + 1] - ref) > tolerance * ref))
    back = np.flatnonzero(np.abs(smooth[last:] - ref) <= tolerance * ref)
    if len(back):
        out["recovery_s"] = float(back[0] / fps)
    out.update(nn_before=ref, opened=opened, recovered=out["recovery_s"] <= recover_within_s if opened else None)
    return out


def body_points(positions, orientations, body_lengths) -> np.ndarray:
    """Each fish's head, middle and tail points [T, N, 3, 3]: its centre and half a body length ahead and
    behind along its heading (orientations [T, N, 4] as w, x, y, z; the body's axis is its local +X)."""
    from ..sim.orientation import rotate_np

    positions = np.asarray(positions, np.float64)
    forward = rotate_np(np.asarray(orientations), np.array([1.0, 0.0, 0.0]))
    half = 0.5 * np.asarray(body_lengths, np.float64)[None, :, None]
    return np.stack([positions + half * forward, positions, positions - half * forward], axis=2)


def transition_smoothness(turn_rates, speeds, fps: float, start: float, blend: float, around_s: float = 4.0) -> dict:
    """The 99th percentile of the step-to-step change in turning rate and in speed in a blend starting at
    ``start`` (s) over ``max(blend, 2 s)``, against the same in the ``around_s`` before and after it:
    {"turning": (during, around, ratio), "speed": (...)}. A smooth blend keeps both ratios at most 1.5
    (docs/shots.md)."""
    span = max(blend, 2.0)
    t = np.arange(1, len(speeds)) / fps
    during = (t >= start) & (t < start + span)
    around = ((t >= start - around_s) & (t < start)) | ((t >= start + span) & (t < start + span + around_s))
    out = {}
    for name, series in (("turning", turn_rates), ("speed", speeds)):
        change = np.abs(np.diff(np.asarray(series, np.float64), axis=0))
        p_during, p_around = np.percentile(change[during], 99), np.percentile(change[around], 99)
        out[name] = (float(p_during), float(p_around), float(p_during / p_around) if p_around > 0 else float("inf"))
    return out

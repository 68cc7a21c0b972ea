"""Procedural fish rig (tuna by default): lofted body, caudal, dorsal, optional anal and two pectoral fins.

Every proportion is a field of :class:`FishRigParams` (a species' TOML ``[rig]`` table sets them, see
docs/species.md): the body's depth and width profile, a caudal fin that is lunate (tuna), forked
(sardine, bream), rounded (angelfish) or heterocercal (shark: a long raised upper lobe), and where the
fins sit and how big they are. The defaults are the original tuna rig, unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

from .rig import Rig
from .shading import ColorPattern

if TYPE_CHECKING:  # pragma: no cover
    import trimesh

HEAD_X = 0.5
"""Snout tip on the body axis, body lengths from the centre (+X is the head)."""
TAIL_X = -0.5
"""Tail tip on the body axis, body lengths from the centre."""


@dataclasses.dataclass(frozen=True)
class FishRigParams:
    """Shape and skeleton of a procedural fish at body length 1 (all lengths in body lengths)."""

    num_joints: int = 12
    """Joints in the spine chain, head to caudal fin base."""
    height_ratio: float = 0.25
    """Maximum body height (dorsal to ventral, fins excluded) over body length."""
    width_ratio: float = 0.15
    """Maximum body width (left to right) over body length."""
    peduncle_ratio: float = 0.03
    """Height of the caudal peduncle (the narrow stalk before the tail fin) over body length."""
    peduncle_width_ratio: float = 0.04
    """Width of the caudal peduncle over body length (tuna keels make it wider than tall)."""
    girth_position: float = 1.0 / 3.0
    """Distance of the maximum girth from the head tip, as a fraction of body length."""
    head_joint_x: float = 0.35
    """x of the first (root) joint; the head ahead of it is rigid."""
    tail_joint_x: float = -0.42
    """x of the last joint, at the caudal fin base; the body loft ends just behind it."""
    caudal_span: float = 0.28
    """Tip-to-tip height of the caudal fin lobes."""
    caudal_fork_depth: float = 0.06
    """How far forward of the lobe tips the fork notch of the caudal fin sits; negative for a rounded
    (convex) tail whose middle reaches furthest back (the lobe tips then sit that far forward)."""
    caudal_lead_power: float = 2.0
    """Exponent of the fin's leading edge, root to tip: higher keeps the lobes broad further out
    (a lunate fin whose chord shows from the side), 1 is a straight swept edge."""
    caudal_trail_power: float = 0.6
    """Exponent of the trailing edge, notch to tip: below 1 a crescent, above 1 a rounded fan."""
    caudal_lower_ratio: float = 1.0
    """Span of the lower lobe over the upper's: 1 symmetric (homocercal), about 0.4-0.6 for a shark."""
    caudal_lower_reach: float = 1.0
    """How far back the lower lobe reaches, as a fraction of the upper lobe's root-to-tip length."""
    snout_power: float = 0.7
    """Exponent of the body profile ahead of the girth: lower is blunter (angelfish), 1 more pointed."""
    taper_power: float = 1.2
    """Exponent of the cosine taper behind the girth: higher narrows the body sooner (deep-bodied fish)."""
    dorsal_fin_height: float = 0.09
    """Height of the dorsal fin tip above the back."""
    dorsal_fin_start: float = 0.45
    """Distance of the dorsal fin's front root from the head tip."""
    dorsal_fin_chord: float = 0.13
    """Root length of the dorsal fin along the body."""
    dorsal_fin_sweep: float = 0.9
    """How far behind the front root the dorsal tip sits, in root chords (0 upright, 1 over the rear root)."""
    dorsal_fin_fullness: float = 1.0
    """Shape of the dorsal fin: 1 a swept spike on a straight root (tuna, shark); 2-4 a long, even fin whose
    root follows the back and whose leading edge rises early (angelfish, bream)."""
    anal_fin_height: float = 0.0
    """Depth of the anal fin tip below the belly; 0 for no anal fin."""
    anal_fin_start: float = 0.62
    """Distance of the anal fin's front root from the head tip."""
    anal_fin_chord: float = 0.1
    """Root length of the anal fin along the body."""
    anal_fin_sweep: float = 0.9
    """How far behind the front root the anal fin's tip sits, in root chords."""
    anal_fin_fullness: float = 1.0
    """Shape of the anal fin's leading edge, as dorsal_fin_fullness."""
    pectoral_fin_length: float = 0.2
    """Root-to-tip length of each pectoral fin."""
    pectoral_fin_start: float = 0.28
    """Distance of the pectoral fins' front root from the head tip."""
    pectoral_fin_chord: float = 0.06
    """Root length of each pectoral fin."""
    pectoral_sweep_deg: float = 30.0
    """Angle of the pectoral fins out from the body axis (0 folded back along the body, 90 straight out)."""
    pectoral_droop_deg: float = 35.0
    """Angle of the pectoral fins below the horizontal (0 spread flat like a shark's)."""
    fin_thickness: float = 0.008
    """Maximum thickness of the fins."""
    rings: int = 36
    """Cross-sections along the body loft (the nose tip and tail cap come on top)."""
    segments: int = 20
    """Vertices around each cross-section (a striped species needs about 40: 20 from back to belly)."""
    stripes: int = 0
    """Dark horizontal stripes along the flank, drawn into the vertex colours (a zebrafish: 4)."""
    # The colour pattern, flat as a species' [rig] table has it: rigs/shading.ColorPattern documents each field
    # and holds the defaults and the checks (pattern()).
    back_color: tuple[float, float, float] | None = ColorPattern.back_color
    stripe_color: tuple[float, float, float] | None = ColorPattern.stripe_color
    interstripe_lift: float = ColorPattern.interstripe_lift
    spots: int = ColorPattern.spots
    spot_start: float = ColorPattern.spot_start
    spot_end: float = ColorPattern.spot_end
    spot_height: float = ColorPattern.spot_height
    fin_tips: float = ColorPattern.fin_tips
    caudal_color: tuple[float, float, float] | None = ColorPattern.caudal_color

    def __post_init__(self) -> None:
        # Every message starts with the field's name: species files report it as "[rig] <message>".
        def need(ok: bool, field: str, rule: str) -> None:
            if not ok:
                raise ValueError(f"{field} = {getattr(self, field)!r} {rule}")

        for f in dataclasses.fields(self):
            if f.name in _COLOR_FIELDS:
                continue
            value = getattr(self, f.name)
            if f.type in ("int", int):
                need(isinstance(value, int) and not isinstance(value, bool), f.name, "must be an integer")
            else:
                need(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
                     f.name, "must be a finite number")
        pattern = self.pattern()  # checks the colours (and makes tuples of TOML's lists)
        for field in _COLOR_FIELDS:
            object.__setattr__(self, field, getattr(pattern, field))
        need(2 <= self.num_joints <= 64, "num_joints", "must be in [2, 64]")
        need(4 <= self.rings <= 400, "rings", "must be in [4, 400]")
        need(6 <= self.segments <= 200, "segments", "must be in [6, 200]")
        need(0 <= self.stripes <= 8, "stripes", "must be in [0, 8]")
        need(self.stripes == 0 or self.segments >= 8 * self.stripes, "stripes",
             f"needs segments >= {8 * self.stripes} (two vertices a band from back to belly)")
        need(0.0 < self.height_ratio <= 1.0, "height_ratio", "must be in (0, 1]")
        need(0.0 < self.width_ratio <= 1.0, "width_ratio", "must be in (0, 1]")
        need(0.0 < self.peduncle_ratio < self.height_ratio, "peduncle_ratio", "must be positive and below height_ratio")
        need(0.0 < self.peduncle_width_ratio < self.width_ratio, "peduncle_width_ratio",
             "must be positive and below width_ratio")
        need(0.1 <= self.girth_position <= 0.7, "girth_position", "must be in [0.1, 0.7]")
        need(-0.2 < self.head_joint_x < HEAD_X, "head_joint_x", "must be in (-0.2, 0.5)")
        need(TAIL_X + 0.03 <= self.tail_joint_x <= self.head_joint_x - 0.2, "tail_joint_x",
             "must be in [-0.47, head_joint_x - 0.2]")
        fin_length = self.tail_joint_x + 0.01 - TAIL_X
        need(-0.8 * fin_length < self.caudal_fork_depth < 0.9 * fin_length, "caudal_fork_depth",
             f"must lie between -0.8 and 0.9 times the caudal fin's length ({fin_length:.3f} from "
             "tail_joint_x to the tail tip)")
        need(self.caudal_fork_depth != 0.0, "caudal_fork_depth", "must not be 0 (use a small value for a straight edge)")
        need(0.02 <= self.caudal_span <= 1.0, "caudal_span", "must be in [0.02, 1]")
        need(0.2 <= self.caudal_lead_power <= 6.0, "caudal_lead_power", "must be in [0.2, 6]")
        need(0.2 <= self.caudal_trail_power <= 6.0, "caudal_trail_power", "must be in [0.2, 6]")
        need(0.1 <= self.caudal_lower_ratio <= 1.0, "caudal_lower_ratio", "must be in [0.1, 1]")
        need(0.2 <= self.caudal_lower_reach <= 1.0, "caudal_lower_reach", "must be in [0.2, 1]")
        need(0.2 <= self.snout_power <= 2.0, "snout_power", "must be in [0.2, 2]")
        need(0.3 <= self.taper_power <= 4.0, "taper_power", "must be in [0.3, 4]")
        for fin in ("dorsal", "anal", "pectoral"):
            start, chord = getattr(self, f"{fin}_fin_start"), getattr(self, f"{fin}_fin_chord")
            need(0.0 < chord <= 0.8, f"{fin}_fin_chord", "must be in (0, 0.8]")
            need(0.02 <= start and start + chord <= HEAD_X - self.tail_joint_x - 0.02, f"{fin}_fin_start",
                 f"must be >= 0.02 with the fin's root ({fin}_fin_start + {fin}_fin_chord) ending ahead of the "
                 "caudal peduncle")
        for fin in ("dorsal", "anal"):
            need(0.0 <= getattr(self, f"{fin}_fin_sweep") <= 2.0, f"{fin}_fin_sweep", "must be in [0, 2]")
            need(1.0 <= getattr(self, f"{fin}_fin_fullness") <= 6.0, f"{fin}_fin_fullness", "must be in [1, 6]")
        need(0.0 < self.dorsal_fin_height <= 1.0, "dorsal_fin_height", "must be in (0, 1]")
        need(0.0 <= self.anal_fin_height <= 1.0, "anal_fin_height", "must be in [0, 1] (0: no anal fin)")
        need(0.0 < self.pectoral_fin_length <= 1.0, "pectoral_fin_length", "must be in (0, 1]")
        need(5.0 <= self.pectoral_sweep_deg <= 90.0, "pectoral_sweep_deg", "must be in [5, 90]")
        need(-30.0 <= self.pectoral_droop_deg <= 80.0, "pectoral_droop_deg", "must be in [-30, 80]")
        need(0.0 < self.fin_thickness <= 0.05, "fin_thickness", "must be in (0, 0.05]")

    def pattern(self) -> ColorPattern:
        """The rig's colour pattern (the pattern fields, checked: ValueError naming the field)."""
        return ColorPattern(**{f.name: getattr(self, f.name) for f in dataclasses.fields(ColorPattern)})

    def fin_root(self, fin: str) -> tuple[float, float]:
        """(x of the front root, root chord) of the 'dorsal', 'anal' or 'pectoral' fin, body coordinates."""
        return HEAD_X - getattr(self, f"{fin}_fin_start"), getattr(self, f"{fin}_fin_chord")


_COLOR_FIELDS = ("back_color", "stripe_color", "caudal_color")


# --- body -------------------------------------------------------------------------------------


def body_end_x(p: FishRigParams) -> float:
    """Where the body (not the caudal fin) ends on the axis, body lengths."""
    return p.tail_joint_x - 0.02


def _profile(x: np.ndarray, p: FishRigParams, peduncle: float, maximum: float) -> np.ndarray:
    """Half-extent of the body at x: elliptic nose up to the girth, cosine taper down to the peduncle."""
    x_end = body_end_x(p)
    u = np.clip((HEAD_X - np.asarray(x, dtype=np.float64)) / (HEAD_X - x_end), 0.0, 1.0)
    u_g = p.girth_position / (HEAD_X - x_end)
    # Exponent < 1 keeps the snout rounded at the tip but more conical than an ellipse.
    front = np.clip(1.0 - ((u_g - u) / u_g) ** 2, 0.0, 1.0) ** p.snout_power
    t = np.clip((u - u_g) / (1.0 - u_g), 0.0, 1.0)
    rp = peduncle / maximum
    back = rp + (1.0 - rp) * (0.5 * (1.0 + np.cos(np.pi * t))) ** p.taper_power
    return 0.5 * maximum * np.where(u < u_g, front, back)


def half_height(x, p: FishRigParams) -> np.ndarray:
    """The body's half depth (dorso-ventral) at axis positions ``x``, body lengths: the side profile."""
    return _profile(x, p, p.peduncle_ratio, p.height_ratio)


def half_width(x, p: FishRigParams) -> np.ndarray:
    """The body's half width (left-right) at axis positions ``x``, body lengths: the top profile."""
    return _profile(x, p, p.peduncle_width_ratio, p.width_ratio)


def _body(p: FishRigParams) -> tuple[np.ndarray, np.ndarray]:
    """Closed loft of elliptic sections from the nose tip to a capped peduncle."""
    x_end = body_end_x(p)
    k = np.arange(1, p.rings + 1)
    u = 0.5 * (1.0 - np.cos(np.pi * k / p.rings))  # denser at the nose and the peduncle
    xs = HEAD_X - u * (HEAD_X - x_end)
    b, c = half_height(xs, p), half_width(xs, p)
    phi = 2.0 * np.pi * np.arange(p.segments) / p.segments
    ring = np.stack([np.broadcast_to(xs[:, None], (p.rings, p.segments)),
                     b[:, None] * np.sin(phi)[None, :],
                     c[:, None] * np.cos(phi)[None, :]], axis=-1).reshape(-1, 3)
    verts = np.concatenate([[[HEAD_X, 0.0, 0.0]], ring, [[x_end, 0.0, 0.0]]])

    s = p.segments
    nose, tail = 0, len(verts) - 1
    idx = 1 + np.arange(p.rings * s).reshape(p.rings, s)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.full(s, nose), idx[0], nxt[0]], axis=1)]
    a, b_, c_, d = idx[:-1], idx[1:], nxt[1:], nxt[:-1]
    faces.append(np.stack([a, b_, c_], axis=-1).reshape(-1, 3))
    faces.append(np.stack([a, c_, d], axis=-1).reshape(-1, 3))
    faces.append(np.stack([np.full(s, tail), nxt[-1], idx[-1]], axis=1))
    return verts, np.concatenate(faces)


# --- fins -------------------------------------------------------------------------------------


def _lens(edge_a: np.ndarray, edge_b: np.ndarray, normal: np.ndarray, half_thickness: float,
          chord_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed, thin, lens-shaped fin between two 3D curves [n+1, 3] that meet at both ends.

    Each row i spans edge_a[i] -> edge_b[i]; interior samples are pushed to +-normal by a
    thickness that vanishes on the outline, so both sides share the outline vertices.
    """
    n = len(edge_a) - 1
    m = chord_samples
    rows = np.arange(1, n)
    u = np.linspace(0.0, 1.0, m + 1)
    grid = edge_a[rows, None, :] * (1.0 - u)[None, :, None] + edge_b[rows, None, :] * u[None, :, None]
    span_taper = np.sin(np.pi * rows / n) ** 0.5
    thick = half_thickness * span_taper[:, None] * np.sin(np.pi * u[1:-1])[None, :] ** 0.5
    offset = thick[..., None] * normal[None, None, :]
    inner = grid[:, 1:-1]
    verts = np.concatenate([
        edge_a[:1], grid[:, 0], grid[:, -1],
        (inner + offset).reshape(-1, 3), (inner - offset).reshape(-1, 3), edge_a[-1:],
    ])
    r = n - 1
    first, ea, eb = 0, 1 + np.arange(r), 1 + r + np.arange(r)
    top_inner = (1 + 2 * r + np.arange(r * (m - 1))).reshape(r, m - 1)
    bot_inner = top_inner + r * (m - 1)
    last = len(verts) - 1

    faces = []
    for inner_idx, flip in ((top_inner, False), (bot_inner, True)):
        side = np.concatenate([ea[:, None], inner_idx, eb[:, None]], axis=1)  # [r, m+1]
        quads_a, quads_b = side[:-1, :-1], side[1:, :-1]
        quads_c, quads_d = side[1:, 1:], side[:-1, 1:]
        tris = [np.stack([quads_a, quads_b, quads_c], -1).reshape(-1, 3),
                np.stack([quads_a, quads_c, quads_d], -1).reshape(-1, 3),
                np.stack([np.full(m, first), side[0, :-1], side[0, 1:]], -1),
                np.stack([np.full(m, last), side[-1, 1:], side[-1, :-1]], -1)]
        tris = np.concatenate(tris)
        faces.append(tris[:, ::-1] if flip else tris)
    return verts, np.concatenate(faces)


def _planform(root_chord: float, length: float, tip_p: float, n: int,
              fullness: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Swept, pointed fin outline in (chord p, span q) coordinates.

    Returns the root edge (q = 0, p from 0 to -root_chord) and the outer edge (leading edge up to the
    tip at (tip_p, length), concave trailing edge back down), both [n+1, 2] and meeting at both ends.
    """
    t = np.linspace(0.0, 1.0, n + 1)
    root = np.stack([-root_chord * t, np.zeros_like(t)], axis=1)
    tau = np.where(t <= 0.5, 2.0 * t, 2.0 - 2.0 * t)
    leading_p = tip_p * tau + 0.15 * root_chord * np.sin(np.pi * tau)
    trailing_p = -root_chord + (tip_p + root_chord) * tau + 0.35 * root_chord * np.sin(np.pi * tau)
    # fullness > 1 lifts the leading edge to near full span early: a long, even fin instead of a spike
    leading_q = 1.0 - (1.0 - tau) ** fullness
    outer = np.stack([np.where(t <= 0.5, leading_p, trailing_p), length * np.where(t <= 0.5, leading_q, tau)], axis=1)
    return root, outer


def caudal_outline(p: FishRigParams, n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Leading and trailing edges [n+1, 2] (x, y) of the caudal fin, lower lobe tip to upper lobe tip.

    Row i is one chord at height y_i; the two edges meet at both lobe tips. The leading edge runs
    from the fin root inside the peduncle back to each tip (exponent caudal_lead_power), the trailing
    edge from the notch (caudal_fork_depth ahead of the rearmost point) out to the tips
    (caudal_trail_power). The rearmost point is x = -0.5: the upper lobe tip of a forked fin, the
    middle of a rounded one.
    """
    v = np.linspace(-1.0, 1.0, n + 1)
    base = p.tail_joint_x + 0.01  # leading edge starts inside the peduncle
    fork = p.caudal_fork_depth
    notch, tip = TAIL_X + max(fork, 0.0), TAIL_X + max(-fork, 0.0)
    upper = 0.5 * p.caudal_span * 2.0 / (1.0 + p.caudal_lower_ratio)
    lower = upper * p.caudal_lower_ratio
    y = np.where(v >= 0, upper, lower) * v
    # the lower lobe of a heterocercal tail reaches only part of the way back
    tip_x = np.where(v >= 0, tip, base + (tip - base) * p.caudal_lower_reach)
    lead_x = base + (tip_x - base) * np.abs(v) ** p.caudal_lead_power
    trail_x = notch + (tip_x - notch) * np.abs(v) ** p.caudal_trail_power
    trail_x = np.minimum(trail_x, lead_x)
    return np.stack([lead_x, y], 1), np.stack([trail_x, y], 1)


def _caudal_fin(p: FishRigParams) -> tuple[np.ndarray, np.ndarray]:
    """The caudal fin in the XY plane (see caudal_outline), a thin lens along Z."""
    lead, trail = caudal_outline(p)
    z = np.zeros((len(lead), 1))
    return _lens(np.concatenate([lead, z], 1), np.concatenate([trail, z], 1),
                 np.array([0.0, 0.0, 1.0]), 0.5 * p.fin_thickness, 6)


def _median_fin(p: FishRigParams, fin: str, side: float) -> tuple[np.ndarray, np.ndarray]:
    """Swept fin on the midline: the dorsal (side=+1) rising from the back, the anal (-1) below the belly."""
    x_front, chord = p.fin_root(fin)
    height = getattr(p, f"{fin}_fin_height")
    sweep = getattr(p, f"{fin}_fin_sweep")
    fullness = getattr(p, f"{fin}_fin_fullness")
    if fullness == 1.0:
        # a short swept fin on a straight root a little inside the body (the original tuna fin)
        x_mid = x_front - 0.5 * chord
        y_root = 0.75 * float(min(half_height(x_front, p), half_height(x_front - chord, p)))
        span = height + float(half_height(x_mid, p)) - y_root
        root, outer = _planform(chord, span, -sweep * chord, 14)

        def to3d(e: np.ndarray) -> np.ndarray:
            return np.stack([x_front + e[:, 0], side * (y_root + e[:, 1]), np.zeros(len(e))], 1)
    else:
        # A long, even fin is drawn over a base that follows the back (or belly) at 0.8 of its
        # half-height: the root stays inside the body all along and the span above the skin is the height.
        inset = 0.2
        root, outer = _planform(chord, 1.0, -sweep * chord, max(14, int(60 * chord)), fullness)

        def to3d(e: np.ndarray) -> np.ndarray:
            x = x_front + e[:, 0]
            skin = half_height(np.clip(x, x_front - chord, x_front), p)
            y = (1.0 - inset) * skin + e[:, 1] * (height + inset * skin)
            return np.stack([x, side * y, np.zeros(len(e))], 1)

    return _lens(to3d(root), to3d(outer), np.array([0.0, 0.0, 1.0]), 0.5 * p.fin_thickness, 5)


def _dorsal_fin(p: FishRigParams) -> tuple[np.ndarray, np.ndarray]:
    """Swept dorsal fin rising from the back."""
    return _median_fin(p, "dorsal", +1.0)


def _pectoral_fin(p: FishRigParams, side: float) -> tuple[np.ndarray, np.ndarray]:
    """Sickle pectoral fin on the right (side=+1) or left (side=-1), swept back and drooping."""
    x_front, chord = p.fin_root("pectoral")
    root, outer = _planform(chord, p.pectoral_fin_length, -0.5 * chord, 14)
    # angle out from the body axis, and below horizontal
    sweep, droop = math.radians(p.pectoral_sweep_deg), math.radians(p.pectoral_droop_deg)
    span_dir = np.array([-math.cos(sweep), -math.sin(sweep) * math.sin(droop), side * math.sin(sweep) * math.cos(droop)])
    xs_root = x_front + root[:, 0]
    y_rel = -0.1
    inset = 0.8 * np.sqrt(1.0 - y_rel ** 2)
    origin = np.stack([xs_root, y_rel * half_height(xs_root, p), side * inset * half_width(xs_root, p)], 1)

    def to3d(e: np.ndarray) -> np.ndarray:
        # Outline points sit on the span direction from the root point with the same chord position.
        return origin + (e[:, 0] - root[:, 0])[:, None] * np.array([1.0, 0.0, 0.0]) + e[:, 1, None] * span_dir

    normal = np.cross(np.array([1.0, 0.0, 0.0]), span_dir)
    return _lens(to3d(root), to3d(outer), normal / np.linalg.norm(normal), 0.5 * p.fin_thickness, 5)


# --- skeleton and weights ---------------------------------------------------------------------


def _joint_positions(p: FishRigParams) -> np.ndarray:
    """Joint x from head to tail, about 2.5x denser at the tail than at the head."""
    t = np.linspace(0.0, 1.0, p.num_joints)
    g = 0.5 * t + 0.5 * np.sin(0.5 * np.pi * t)
    return p.head_joint_x + (p.tail_joint_x - p.head_joint_x) * g


def _cubic_bspline(d: np.ndarray) -> np.ndarray:
    """Uniform cubic B-spline kernel (support |d| < 2, partition of unity on integer shifts)."""
    a = np.abs(d)
    return np.where(a < 1.0, 2.0 / 3.0 - a ** 2 + 0.5 * a ** 3,
                    np.where(a < 2.0, (2.0 - a) ** 3 / 6.0, 0.0))


def _skin(bind_x: np.ndarray, joint_x: np.ndarray, tail_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Smooth weights along the spine: a cubic B-spline over the bone coordinate, <= 4 influences.

    Bone j spans joint j to joint j+1 (the last bone runs to the tail tip); a vertex at a bone's
    middle is 2/3 on that bone, and the ends fold the out-of-range kernel weights onto the end bones.
    """
    nj = len(joint_x)
    knots = np.concatenate([joint_x, [tail_x]])[::-1]  # increasing x, bone coordinate decreasing
    bone_coord = np.interp(bind_x, knots, np.arange(nj, -1, -1, dtype=np.float64))
    centre = bone_coord - 0.5
    base = np.floor(centre).astype(np.int64)
    dense = np.zeros((len(bind_x), nj), dtype=np.float64)
    rows = np.arange(len(bind_x))
    for off in (-1, 0, 1, 2):
        j = base + off
        np.add.at(dense, (rows, np.clip(j, 0, nj - 1)), _cubic_bspline(centre - j))
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    weights = np.take_along_axis(dense, order, axis=1)
    weights /= weights.sum(axis=1, keepdims=True)
    return order.astype(np.int32), weights.astype(np.float32)


def _oriented(verts: np.ndarray, faces: np.ndarray) -> "trimesh.Trimesh":
    import trimesh

    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def build_fish_rig(params: FishRigParams = FishRigParams(), name: str = "tuna") -> Rig:
    """Build a skinned fish rig (body + caudal, dorsal, anal when anal_fin_height > 0, and two pectoral
    fins) at body length 1, shaped by ``params``."""
    import trimesh

    p = params
    pieces = {
        "body": _body(p),
        "caudal_fin": _caudal_fin(p),
        "dorsal_fin": _dorsal_fin(p),
        "pectoral_fin_right": _pectoral_fin(p, +1.0),
        "pectoral_fin_left": _pectoral_fin(p, -1.0),
    }
    if p.anal_fin_height > 0:
        pieces["anal_fin"] = _median_fin(p, "anal", -1.0)
    meshes = {k: _oriented(*v) for k, v in pieces.items()}
    parts, start = [], 0
    for part_name, mesh in meshes.items():
        parts.append((part_name, start, start + len(mesh.vertices)))
        start += len(mesh.vertices)
    merged = trimesh.util.concatenate(list(meshes.values()))
    points = np.asarray(merged.vertices, dtype=np.float64)

    joint_x = _joint_positions(p)
    nj = p.num_joints
    names = ["root"]
    for i in range(1, nj):
        names.append(f"{names[-1]}/spine{i}")
    rest_local = np.tile(np.eye(4), (nj, 1, 1))
    rest_local[0, 3, 0] = joint_x[0]
    rest_local[1:, 3, 0] = np.diff(joint_x)
    bind_world = np.tile(np.eye(4), (nj, 1, 1))
    bind_world[:, 3, 0] = joint_x

    # Fins follow the spine at their root so they move rigidly instead of stretching along the body.
    bind_x = points[:, 0].copy()
    roots = {"dorsal_fin": p.fin_root("dorsal"), "anal_fin": p.fin_root("anal"),
             "pectoral_fin_right": p.fin_root("pectoral"), "pectoral_fin_left": p.fin_root("pectoral")}
    for part_name, a, b in parts:
        if part_name in roots:
            front, chord = roots[part_name]
            bind_x[a:b] = np.clip(bind_x[a:b], front - chord, front)
    indices, weights = _skin(bind_x, joint_x, TAIL_X)

    return Rig(
        name=name,
        points=points,
        faces=np.asarray(merged.faces),
        normals=np.asarray(merged.vertex_normals),
        joint_names=tuple(names),
        rest_local=rest_local,
        bind_world=bind_world,
        joint_x=joint_x,
        skin_indices=indices,
        skin_weights=weights,
        parts=tuple(parts),
        stripes=p.stripes,
        pattern=p.pattern(),
    )

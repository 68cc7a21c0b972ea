"""Countershaded fish colours: per-vertex colours, dark on the back and light on the belly, per fish.

Pelagic fish such as tuna are dark above and silvery below. :func:`countershade_weights` places every
rig vertex between belly (0) and back (1); :func:`fish_vertex_colors` turns each fish's own colour
(the AnimationCache's ``colors``) into its vertex colours with those weights, and with a rig's
``stripes`` (:func:`stripe_mask`: a zebrafish's dark horizontal bands) on the flank. The back is a
fifth of the colour and the belly 85 % of the way to white, so that a default render lit from the side
shows a belly at least twice as bright as the back. :func:`rig_vertex_colors` does all of it for a rig.
The glTF writer stores the result as each fish's ``COLOR_0`` and the USD writer as each fish's
``primvars:displayColor`` (exporters/usd_material.py); tests/test_gltf_export.py checks that both files
carry the same colours. A rig's :class:`ColorPattern` (FishRigParams fields) adds what a species shows beyond
that: a back colour of its own (the tuna's dark blue), stripes of a colour of their own (the emperor
angelfish's blue between yellow), a row of dark spots on the flank (:func:`spot_mask`: the sardine's), black
fin tips (:func:`fin_tip_mask`: the blacktip reef shark's) and a caudal fin colour. Patterns are vertex
colours, not textures: a striped or spotted rig has more vertices instead (docs/species.md says what that
costs). numpy only.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .rig import Rig

__all__ = ["BACK_SHADE", "BELLY_LIFT", "BIRD_SHADING", "STRIPE_SHADE", "SPOT_SHADE", "FIN_TIP_SHADE", "ROUGHNESS",
           "METALLIC", "ColorPattern", "countershade_weights", "stripe_mask", "spot_mask", "fin_tip_mask",
           "fish_vertex_colors", "rig_vertex_colors"]

BACK_SHADE = 0.2
"""The back's colour is the fish's colour times this (darker)."""
BELLY_LIFT = 0.85
"""The belly's colour is the fish's colour moved this far towards white (lighter, silvery)."""
STRIPE_SHADE = 0.2
"""A stripe is the fish's colour times this, tinted blue (a zebrafish's dark blue bands)."""
STRIPE_TINT = (0.0, 0.01, 0.05)
SPOT_SHADE = 0.15
"""A spot is the fish's colour times this, tinted as the stripes (a sardine's blue-black spots)."""
FIN_TIP_SHADE = 0.04
"""A black fin tip is the fish's colour times this."""
FIN_WEIGHT = 0.75
"""Countershading weight of the fins of a rig with black fin tips (1 the back's colour, 1/2 the flank's)."""
ROUGHNESS = 0.35
"""Surface roughness of the fish materials (glTF roughnessFactor, UsdPreviewSurface roughness)."""
METALLIC = 0.1
"""Metalness of the fish materials (a faint sheen of the scales)."""
_BINS = 48  # x bins of the body outline that the height of a vertex is measured against


def _check_rgb(value, field: str):
    """``value`` as a tuple of three floats in [0, 1] (None stays None); ValueError naming ``field``."""
    if value is None:
        return None
    ok = isinstance(value, (list, tuple)) and len(value) == 3 and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) and 0.0 <= c <= 1.0
        for c in value)
    if not ok:
        raise ValueError(f"{field} = {value!r} must be three numbers in [0, 1] (linear RGB)")
    return tuple(float(c) for c in value)


@dataclasses.dataclass(frozen=True)
class ColorPattern:
    """What a rig's colours show beyond countershading and stripes (FishRigParams' fields of the same names;
    docs/species.md). Colours are linear RGB in [0, 1]; None keeps the countershaded default."""

    back_color: tuple[float, float, float] | None = None
    """The back's (and the fins') colour, the same for every fish; None: the fish's colour times BACK_SHADE."""
    stripe_color: tuple[float, float, float] | None = None
    """The stripes' colour; None: the fish's colour times STRIPE_SHADE, tinted blue."""
    interstripe_lift: float = 0.5
    """How far the interstripes are lifted from the fish's colour towards white (0: the colour itself)."""
    spots: int = 0
    """Dark spots in a row along each flank (a sardine: 5)."""
    spot_start: float = 0.24
    """Distance of the first spot's centre from the snout, body lengths."""
    spot_end: float = 0.52
    """Distance of the last spot's centre from the snout, body lengths."""
    spot_height: float = 0.2
    """Height of the row within the body's section, -1 belly to +1 back."""
    fin_tips: float = 0.0
    """Outer share of every fin's span drawn black, the rest of the fin a little lighter than the back (0: none)."""
    caudal_color: tuple[float, float, float] | None = None
    """The caudal fin's colour; None: as the other fins."""

    def __post_init__(self) -> None:
        for field in ("back_color", "stripe_color", "caudal_color"):
            object.__setattr__(self, field, _check_rgb(getattr(self, field), field))
        if not 0.0 <= self.interstripe_lift <= 1.0:
            raise ValueError(f"interstripe_lift = {self.interstripe_lift!r} must be in [0, 1]")
        if not 0 <= self.spots <= 12:
            raise ValueError(f"spots = {self.spots!r} must be in [0, 12]")
        if not 0.0 < self.spot_start <= self.spot_end < 1.0:
            raise ValueError(f"spot_start = {self.spot_start!r} must be in (0, spot_end] with spot_end < 1")
        if not -1.0 < self.spot_height < 1.0:
            raise ValueError(f"spot_height = {self.spot_height!r} must be in (-1, 1)")
        if not 0.0 <= self.fin_tips < 1.0:
            raise ValueError(f"fin_tips = {self.fin_tips!r} must be in [0, 1)")


def _body_heights(rig: "Rig") -> tuple[np.ndarray, np.ndarray]:
    """(u, body): each vertex's height within the body's section at its x, -1 belly to +1 back, and the mask
    of body vertices (the rig's ``body`` part; every vertex of a rig without parts)."""
    pts = np.asarray(rig.points, np.float64)
    body = np.zeros(len(pts), bool)
    for name, start, stop in getattr(rig, "parts", ()) or ():
        if name == "body":
            body[start:stop] = True
    if not body.any():
        body[:] = True
    x, y = pts[:, 0], pts[:, 1]
    edges = np.linspace(x[body].min(), x[body].max(), _BINS + 1)
    bins = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, _BINS - 1)
    lo = np.full(_BINS, np.inf)
    hi = np.full(_BINS, -np.inf)
    np.minimum.at(lo, bins[body], y[body])
    np.maximum.at(hi, bins[body], y[body])
    filled = np.isfinite(lo)
    centres = 0.5 * (edges[:-1] + edges[1:])
    lo = np.interp(centres, centres[filled], lo[filled])  # empty bins take their neighbours' outline
    hi = np.interp(centres, centres[filled], hi[filled])
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), 1e-6)
    return np.clip((y - mid[bins]) / half[bins], -1.0, 1.0), body


FLANK = 0.7
"""A striped rig's flank: heights -FLANK to +FLANK of each section (-1 belly, +1 back)."""


def stripe_mask(rig: "Rig") -> np.ndarray:
    """[V] float32 over a striped rig's flank (body vertices within +-FLANK of mid-height): 1 on its dark
    stripes, 0 on the light interstripes between them (``2 stripes - 1`` equal bands, dark ones first and
    last); -1 elsewhere (back, belly, fins: countershaded as any fish). All -1 for a rig without stripes."""
    u, body = _body_heights(rig)
    n = int(getattr(rig, "stripes", 0) or 0)
    mask = np.full(len(u), -1.0, np.float32)
    if n <= 0:
        return mask
    flank = body & (np.abs(u) < FLANK)
    band = np.floor((u + FLANK) / (2 * FLANK) * (2 * n - 1))
    mask[flank] = (band[flank] % 2 == 0).astype(np.float32)
    return mask


def _pattern(rig: "Rig") -> ColorPattern:
    return getattr(rig, "pattern", None) or ColorPattern()


def spot_mask(rig: "Rig") -> np.ndarray:
    """[V] bool: the body vertices of the rig's row of dark spots (its pattern's ``spots``) on both flanks.

    The centres are evenly spaced from ``spot_start`` to ``spot_end`` behind the snout at ``spot_height``
    within the section; a vertex belongs to a spot within a third of the spacing along the body and 0.15
    of the section's half-height, and each spot takes at least the vertex nearest its centre on each
    flank, so that a coarse rig still draws every spot. All False for a rig without spots."""
    pat = _pattern(rig)
    u, body = _body_heights(rig)
    mask = np.zeros(len(u), bool)
    if pat.spots <= 0:
        return mask
    pts = np.asarray(rig.points, np.float64)
    head = pts[body, 0].max()
    centres = head - np.linspace(pat.spot_start, pat.spot_end, pat.spots)
    spacing = (pat.spot_end - pat.spot_start) / max(pat.spots - 1, 1) if pat.spots > 1 else 0.1
    for side in (1.0, -1.0):
        flank = np.flatnonzero(body & (side * pts[:, 2] > 0))
        for xc in centres:
            d = np.hypot((pts[flank, 0] - xc) / (spacing / 3.0), (u[flank] - pat.spot_height) / 0.15)
            mask[flank[d < 1.0]] = True
            mask[flank[np.argmin(d)]] = True
    return mask


def fin_tip_mask(rig: "Rig") -> np.ndarray:
    """[V] bool: the outer ``fin_tips`` share of each fin (every named part but ``body``; each lobe of the
    caudal fin), measured as the distance from the body axis between the fin's nearest and farthest vertex.
    All False without fin tips."""
    pat = _pattern(rig)
    pts = np.asarray(rig.points, np.float64)
    mask = np.zeros(len(pts), bool)
    if pat.fin_tips <= 0:
        return mask
    for name, start, stop in getattr(rig, "parts", ()) or ():
        if name == "body" or stop <= start:
            continue
        r = np.hypot(pts[start:stop, 1], pts[start:stop, 2])
        # each lobe of a caudal fin has its own tip (a shark's lower lobe is the shorter)
        lobes = [pts[start:stop, 1] >= 0, pts[start:stop, 1] < 0] if name == "caudal_fin" else [np.ones(len(r), bool)]
        for lobe in lobes:
            if lobe.any():
                lo, hi = r[lobe].min(), r[lobe].max()
                mask[start:stop][lobe] = r[lobe] > lo + (1.0 - pat.fin_tips) * (hi - lo)
    return mask


def countershade_weights(rig: "Rig") -> np.ndarray:
    """[V] float32 in [0, 1]: 1 on the back, 0 on the belly, from each vertex's height within the body.

    Body vertices are placed by their height between the lowest and highest body vertex at the same x
    (the section of the body they belong to), through a smoothstep, so that the flank is the fish's
    own colour and back and belly change over a band rather than a line. Fins (the rig's named parts
    other than ``body``) take the back's shade, as tuna, sardine and zebrafish fins are dark. A rig
    without named parts is shaded by height alone.
    """
    u, body = _body_heights(rig)
    s = np.clip((u + 0.6) / 1.2, 0.0, 1.0)
    w = s * s * (3.0 - 2.0 * s)
    w[~body] = 1.0
    return w.astype(np.float32)


BIRD_SHADING = (0.8, 0.15)
"""(back shade, belly lift) of a bird: corvids and starlings are dark all over, a little lighter below."""


def fish_vertex_colors(weights: np.ndarray, colors: np.ndarray, stripes: np.ndarray | None = None,
                       back_shade: float = BACK_SHADE, belly_lift: float = BELLY_LIFT,
                       back_color=None, stripe_color=None, interstripe_lift: float = 0.5) -> np.ndarray:
    """[N, V, 3] float32 linear RGB: each fish's colour ``colors`` [N, 3] countershaded by ``weights`` [V],
    and on a striped flank the bands of ``stripes`` [V] (:func:`stripe_mask`: 1 dark, 0 light, -1 none).

    The back is ``BACK_SHADE`` times the colour (or ``back_color``), the belly the colour lifted ``BELLY_LIFT``
    of the way to white, the flank (weight 1/2) about the colour itself; so two fish of different colours
    differ at every vertex (but on a ``back_color`` back). A stripe is ``STRIPE_SHADE`` times the colour,
    tinted blue (or ``stripe_color``); an interstripe the colour lifted ``interstripe_lift`` towards white.
    """
    c = np.clip(np.asarray(colors, np.float32), 0.0, 1.0)[:, None, :]
    w = np.asarray(weights, np.float32)[None, :, None]
    back = back_shade * c if back_color is None else np.broadcast_to(np.asarray(back_color, np.float32), c.shape)
    belly = c + belly_lift * (1.0 - c)
    out = (1.0 - w) * belly + w * back
    if stripes is not None and np.any(np.asarray(stripes) >= 0):
        m = np.asarray(stripes, np.float32)
        if stripe_color is None:
            dark = STRIPE_SHADE * c + np.asarray(STRIPE_TINT, np.float32)
        else:
            dark = np.broadcast_to(np.asarray(stripe_color, np.float32), c.shape)
        light = c + interstripe_lift * (1.0 - c)  # the interstripes: the fish's colour, lifted (silvery)
        out = np.where((m == 1.0)[None, :, None], dark, np.where((m == 0.0)[None, :, None], light, out))
    return np.ascontiguousarray(out, np.float32)


def rig_vertex_colors(rig: "Rig", colors: np.ndarray) -> np.ndarray:
    """[N, V, 3]: :func:`fish_vertex_colors` with the rig's own countershading, stripes and pattern (a bird's
    countershading much weaker: :data:`BIRD_SHADING`): fins a little lighter than the back with black tips where the
    pattern has ``fin_tips``, the caudal fin its ``caudal_color``, the row of spots ``SPOT_SHADE`` times the
    colour, tinted blue."""
    back, belly = BIRD_SHADING if getattr(rig, "agent", "fish") == "bird" else (BACK_SHADE, BELLY_LIFT)
    pat = _pattern(rig)
    weights = countershade_weights(rig)
    if pat.fin_tips > 0:  # fins between the flank's colour and the back's, so that their black tips show
        body = np.zeros(len(weights), bool)
        for name, start, stop in rig.parts:
            body[start:stop] |= name == "body"
        weights = np.where(body, weights, FIN_WEIGHT).astype(np.float32)
    out = fish_vertex_colors(weights, colors, stripe_mask(rig), back, belly, pat.back_color, pat.stripe_color,
                             pat.interstripe_lift)
    c = np.clip(np.asarray(colors, np.float32), 0.0, 1.0)[:, None, :]
    if pat.caudal_color is not None:
        for name, start, stop in rig.parts:
            if name == "caudal_fin":
                out[:, start:stop] = np.asarray(pat.caudal_color, np.float32)
    out = np.where(fin_tip_mask(rig)[None, :, None], FIN_TIP_SHADE * c, out)
    spot = SPOT_SHADE * c + np.asarray(STRIPE_TINT, np.float32)
    out = np.where(spot_mask(rig)[None, :, None], spot, out)
    return np.ascontiguousarray(out, np.float32)

"""Countershaded fish colours: per-vertex colours, dark on the back and light on the belly, per fish.

Pelagic fish such as tuna are dark above and silvery below. :func:`countershade_weights` places every
rig vertex between belly (0) and back (1); :func:`fish_vertex_colors` turns each fish's own colour
(the AnimationCache's ``colors``) into its vertex colours with those weights, and with a rig's
``stripes`` (:func:`stripe_mask`: a zebrafish's dark horizontal bands) on the flank. The back is a
fifth of the colour and the belly 85 % of the way to white, so that a default render lit from the side
shows a belly at least twice as bright as the back. :func:`rig_vertex_colors` does all of it for a rig.
The glTF writer stores the result as each fish's ``COLOR_0`` and the USD writer as each fish's
``primvars:displayColor`` (exporters/usd_material.py); tests/test_gltf_export.py checks that both files
carry the same colours. Patterns are vertex colours, not textures: a striped rig has more vertices around
its sections instead (docs/species.md says what that costs). numpy only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .rig import Rig

__all__ = ["BACK_SHADE", "BELLY_LIFT", "BIRD_SHADING", "STRIPE_SHADE", "ROUGHNESS", "METALLIC", "countershade_weights",
           "stripe_mask", "fish_vertex_colors", "rig_vertex_colors"]

BACK_SHADE = 0.2
"""The back's colour is the fish's colour times this (darker)."""
BELLY_LIFT = 0.85
"""The belly's colour is the fish's colour moved this far towards white (lighter, silvery)."""
STRIPE_SHADE = 0.2
"""A stripe is the fish's colour times this, tinted blue (a zebrafish's dark blue bands)."""
STRIPE_TINT = (0.0, 0.01, 0.05)
ROUGHNESS = 0.35
"""Surface roughness of the fish materials (glTF roughnessFactor, UsdPreviewSurface roughness)."""
METALLIC = 0.1
"""Metalness of the fish materials (a faint sheen of the scales)."""
_BINS = 48  # x bins of the body outline that the height of a vertex is measured against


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
                       back_shade: float = BACK_SHADE, belly_lift: float = BELLY_LIFT) -> np.ndarray:
    """[N, V, 3] float32 linear RGB: each fish's colour ``colors`` [N, 3] countershaded by ``weights`` [V],
    and on a striped flank the bands of ``stripes`` [V] (:func:`stripe_mask`: 1 dark, 0 light, -1 none).

    The back is ``BACK_SHADE`` times the colour, the belly the colour lifted ``BELLY_LIFT`` of the way to
    white, the flank (weight 1/2) about the colour itself; so two fish of different colours differ at
    every vertex. A stripe is ``STRIPE_SHADE`` times the colour, tinted blue; an interstripe the colour
    lifted half way to white.
    """
    c = np.clip(np.asarray(colors, np.float32), 0.0, 1.0)[:, None, :]
    w = np.asarray(weights, np.float32)[None, :, None]
    back = back_shade * c
    belly = c + belly_lift * (1.0 - c)
    out = (1.0 - w) * belly + w * back
    if stripes is not None and np.any(np.asarray(stripes) >= 0):
        m = np.asarray(stripes, np.float32)
        dark = STRIPE_SHADE * c + np.asarray(STRIPE_TINT, np.float32)
        light = c + 0.5 * (1.0 - c)  # the interstripes: the fish's colour, lifted (silvery)
        out = np.where((m == 1.0)[None, :, None], dark, np.where((m == 0.0)[None, :, None], light, out))
    return np.ascontiguousarray(out, np.float32)


def rig_vertex_colors(rig: "Rig", colors: np.ndarray) -> np.ndarray:
    """[N, V, 3]: :func:`fish_vertex_colors` with the rig's own countershading and stripes (a bird's much
    weaker: :data:`BIRD_SHADING`)."""
    back, belly = BIRD_SHADING if getattr(rig, "agent", "fish") == "bird" else (BACK_SHADE, BELLY_LIFT)
    return fish_vertex_colors(countershade_weights(rig), colors, stripe_mask(rig), back, belly)

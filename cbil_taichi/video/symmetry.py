"""A reference scene's tank symmetries applied to clips: the copies a clip of a symmetric tank stands for."""

from __future__ import annotations

import numpy as np


def symmetric_copies(clips: np.ndarray, scene) -> list[np.ndarray]:
    """The clips [N, T, H, W] under each of the scene's tank symmetries (identity first), mapped about
    the tank's centre in the clip; a transform that would not map pixels onto pixels (a centre off the
    half-pixel grid) or, for quarter turns, a tank that is not square in the clip, is left out."""
    clips = np.asarray(clips, bool)
    out = [clips]
    if scene.symmetry == "none":
        return out
    u0, v0, u1, v1 = scene.tank_image_box
    cu, cv = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    h, w = clips.shape[-2:]
    ok_u, ok_v = abs(2 * cu - round(2 * cu)) < 0.1, abs(2 * cv - round(2 * cv)) < 0.1

    def moved(a, rows, cols):
        """a[..., rows[i], cols[j]] where the source index is inside the clip, background elsewhere."""
        r_ok, c_ok = (rows >= 0) & (rows < h), (cols >= 0) & (cols < w)
        res = np.zeros_like(a)
        res[..., r_ok[:, None] & c_ok[None, :]] = a[..., np.clip(rows, 0, h - 1)[:, None],
                                                     np.clip(cols, 0, w - 1)[None, :]][..., r_ok[:, None] & c_ok[None, :]]
        return res

    i, j = np.arange(h), np.arange(w)
    flip_cols = int(round(2 * cu)) - 1 - j      # u -> 2 cu - u
    flip_rows = int(round(2 * cv)) - 1 - i
    if ok_u:
        out.append(moved(clips, i, flip_cols))
    if ok_v:
        out.append(moved(clips, flip_rows, j))
    if ok_u and ok_v:
        out.append(moved(clips, flip_rows, flip_cols))
    square = abs((u1 - u0) - (v1 - v0)) < 0.05 * (u1 - u0)
    if scene.symmetry == "d4" and square and ok_u and ok_v and abs(cu - cv - round(cu - cv)) < 0.1:
        # the transpose about the centre: (u, v) -> (cu + (v - cv), cv + (u - cu)), then its flips
        d = int(round(cu - cv))
        t = np.zeros_like(clips)
        rr, cc = np.meshgrid(i, j, indexing="ij")
        sr, sc = cc - d, rr + d                  # output pixel (r, c) reads input (c - d, r + d)
        okm = (sr >= 0) & (sr < h) & (sc >= 0) & (sc < w)
        t[..., okm] = clips[..., sr[okm], sc[okm]]
        out += [t, moved(t, i, flip_cols), moved(t, flip_rows, j), moved(t, flip_rows, flip_cols)]
    return out

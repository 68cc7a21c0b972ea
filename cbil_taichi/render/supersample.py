"""Silhouettes with "any" coverage: a clip pixel is fish when a fish meets any part of it.

Segmented reference videos reach the clip resolution through :func:`cbil_taichi.video.segment.resize_keep_aspect`
with its default ``rule="any"``: an output pixel is foreground when any part of its footprint in the full
resolution frame is. A fish a few output pixels long then covers every pixel its body touches, about one output
pixel more than point sampling at the pixel centres lights (what :class:`SilhouetteRenderer` does).
:class:`SupersampledRenderer` reproduces the rule for rendered schools:

* orthographic cameras (the top views of tanks): exactly. Each body ellipsoid's shadow along the view is an
  ellipse in the image plane; a pixel is lit when that ellipse meets the pixel's square grown by ``grow_px`` on
  each side (the least value of the ellipse's quadratic form over the square, from its four edges, is <= 1).
  ``grow_px`` stands in for ``cv2.INTER_AREA``'s partly covered source pixels at a footprint's edges (about one
  source pixel). The tail fin, a vertical plane, is edge-on from straight above and draws nothing there, as in
  the base renderer.
* other cameras: by sampling, ``factor x factor`` ray samples spread evenly over the grown square, the pixel lit
  at the first hit.

It draws straight into the output frames: no large buffer to clear or pool, and the work grows with the area the
fish cover (16 environments of 8 zebrafish at 64 x 64: about 2 ms a frame batch on 2 CPU cores). Everything else
is :class:`~cbil_taichi.render.silhouette.SilhouetteRenderer` (same body, cameras and API); ``min_width_px``
counts 1 / ``factor`` pixels here.

No ``from __future__ import annotations`` here (Taichi kernels need real annotations).
"""

import math

import numpy as np
import taichi as ti

from .silhouette import SilhouetteRenderer


@ti.data_oriented
class SupersampledRenderer(SilhouetteRenderer):
    """A SilhouetteRenderer lighting every pixel a fish meets (its square grown by ``grow_px``; see the module)."""

    def __init__(self, num_envs: int, max_agents: int, camera, width: int = 64, height: int = 64,
                 factor: int = 8, grow_px: float = 0.0, **kwargs):
        if isinstance(factor, bool) or not isinstance(factor, (int, np.integer)) or not 1 <= int(factor) <= 32:
            raise ValueError(f"factor must be an integer in [1, 32], got {factor!r}")
        if isinstance(grow_px, bool) or not isinstance(grow_px, (int, float)) or not 0.0 <= float(grow_px) <= 1.0:
            raise ValueError(f"grow_px must be a number in [0, 1], got {grow_px!r}")
        self.factor = int(factor)
        self.grow_px = float(grow_px)
        self.pad_px = float((0.5 + self.grow_px) * math.sqrt(2.0))
        super().__init__(num_envs, max_agents, camera, width=width, height=height, **kwargs)

    @ti.func
    def _sample(self, u, v, s):
        """Continuous image coordinates of sub-sample s of pixel (u, v)'s square grown by grow_px."""
        step = (1.0 + 2.0 * self.grow_px) / self.factor
        i = ti.cast(s % self.factor, ti.f32)
        j = ti.cast(s // self.factor, ti.f32)
        return ti.cast(u, ti.f32) - self.grow_px + (i + 0.5) * step, ti.cast(v, ti.f32) - self.grow_px + (j + 0.5) * step

    @ti.func
    def _edge_min(self, m00, m01, m11, fixed, lo, hi, first):
        """Least q over a rectangle edge: q = m00 a^2 + 2 m01 a b + m11 b^2 with a = fixed (first = 1) or
        b = fixed (first = 0), the other coordinate in [lo, hi]."""
        q = 0.0
        if first == 1:
            b = ti.min(ti.max(-m01 * fixed / m11, lo), hi)
            q = m00 * fixed * fixed + 2.0 * m01 * fixed * b + m11 * b * b
        else:
            a = ti.min(ti.max(-m01 * fixed / m00, lo), hi)
            q = m00 * a * a + 2.0 * m01 * a * fixed + m11 * fixed * fixed
        return q

    @ti.func
    def _ellipse_meets_rect(self, m00, m01, m11, a_lo, a_hi, b_lo, b_hi):
        """Whether the ellipse q(a, b) <= 1 about the origin meets the rectangle [a_lo, a_hi] x [b_lo, b_hi]."""
        meets = 0
        if a_lo <= 0.0 and a_hi >= 0.0 and b_lo <= 0.0 and b_hi >= 0.0:
            meets = 1
        else:
            q = ti.min(ti.min(self._edge_min(m00, m01, m11, a_lo, b_lo, b_hi, 1),
                              self._edge_min(m00, m01, m11, a_hi, b_lo, b_hi, 1)),
                       ti.min(self._edge_min(m00, m01, m11, b_lo, a_lo, a_hi, 0),
                              self._edge_min(m00, m01, m11, b_hi, a_lo, a_hi, 0)))
            if q <= 1.0:
                meets = 1
        return meets

    @ti.func
    def _draw(self, e, k, pos, q, bl, phase, amp, bend):
        """Pose primitive k of one fish and light the pixels of frame e it meets (exact for orthographic views,
        sampled otherwise)."""
        is_fin = k == self.num_samples
        c, ex, ey, ez = self._pose(k, pos, q, bl, phase, amp, bend)
        n_sub = self.factor * self.factor
        if not is_fin:
            sa, sb, sc = self._table[k, 1] * bl, self._table[k, 2] * bl, self._table[k, 3] * bl
            mpp = self._metres_per_pixel(c)
            if self._min_width[None] > 0:
                half = 0.5 * self._min_width[None] * mpp / self.factor
                sa, sb, sc = ti.max(sa, half), ti.max(sb, half), ti.max(sc, half)
            rb = ti.max(sa, ti.max(sb, sc))
            u0, u1, v0, v1 = self._bbox(c, rb + self.pad_px * mpp)
            if ti.cast(self._cam[0], ti.i32) == 2:
                # orthographic: the ellipsoid's shadow along the view is an ellipse in the image plane;
                # a sub-sample is covered when its offset (a, b) from the centre satisfies [a b] M [a b]^T <= 1
                right, up, fwd = self._cam3(6), self._cam3(9), self._cam3(12)
                ia, ib, ic = 1.0 / (sa * sa), 1.0 / (sb * sb), 1.0 / (sc * sc)
                xf, yf, zf = ex.dot(fwd), ey.dot(fwd), ez.dot(fwd)
                xr, yr, zr = ex.dot(right), ey.dot(right), ez.dot(right)
                xu, yu, zu = ex.dot(up), ey.dot(up), ez.dot(up)
                faf = xf * xf * ia + yf * yf * ib + zf * zf * ic
                raf = xr * xf * ia + yr * yf * ib + zr * zf * ic
                uaf = xu * xf * ia + yu * yf * ib + zu * zf * ic
                m00 = xr * xr * ia + yr * yr * ib + zr * zr * ic - raf * raf / faf
                m11 = xu * xu * ia + yu * yu * ib + zu * zu * ic - uaf * uaf / faf
                m01 = xr * xu * ia + yr * yu * ib + zr * zu * ic - raf * uaf / faf
                w0 = self._cam3(3) - c
                a0 = w0.dot(right) - self._cam[17] / self._cam[15]
                b0 = w0.dot(up) + self._cam[18] / self._cam[16]
                if (c - self._cam3(3)).dot(fwd) + rb > 0:
                    g = self.grow_px
                    # the pixels the ellipse's own bounding box (grown by g) touches
                    det = ti.max(m00 * m11 - m01 * m01, 1e-30)
                    half_u = ti.sqrt(ti.max(m11 / det, 0.0)) * self._cam[15] + g
                    half_v = ti.sqrt(ti.max(m00 / det, 0.0)) * self._cam[16] + g
                    cu = -a0 * self._cam[15]
                    cv = b0 * self._cam[16]
                    w_px, h_px = ti.cast(self._cam[1], ti.i32), ti.cast(self._cam[2], ti.i32)
                    u0 = ti.max(ti.cast(ti.floor(ti.max(cu - half_u, -1.0)), ti.i32), 0)
                    u1 = ti.min(ti.cast(ti.floor(ti.min(cu + half_u, self._cam[1] + 1.0)), ti.i32), w_px - 1)
                    v0 = ti.max(ti.cast(ti.floor(ti.max(cv - half_v, -1.0)), ti.i32), 0)
                    v1 = ti.min(ti.cast(ti.floor(ti.min(cv + half_v, self._cam[2] + 1.0)), ti.i32), h_px - 1)
                    for v in range(v0, v1 + 1):
                        for u in range(u0, u1 + 1):
                            a_lo = a0 + (ti.cast(u, ti.f32) - g) / self._cam[15]
                            a_hi = a0 + (ti.cast(u, ti.f32) + 1.0 + g) / self._cam[15]
                            b_lo = b0 - (ti.cast(v, ti.f32) + 1.0 + g) / self._cam[16]
                            b_hi = b0 - (ti.cast(v, ti.f32) - g) / self._cam[16]
                            if self._ellipse_meets_rect(m00, m01, m11, a_lo, a_hi, b_lo, b_hi) == 1:
                                self.frames[e, v, u] = ti.u8(1)
                u1 = u0 - 1  # done: skip the general ray loop below
            for v in range(v0, v1 + 1):
                for u in range(u0, u1 + 1):
                    hit = 0
                    for s in range(n_sub):
                        if hit == 0:
                            px, py = self._sample(u, v, s)
                            o, d = self._ray_at(px, py)
                            hit = self._ray_hits_body(o, d, c, ex, ey, ez, sa, sb, sc, rb)
                    if hit == 1:
                        self.frames[e, v, u] = ti.u8(1)
        else:
            rb = self.fin_radius * bl
            centre = c - ex * (0.5 * self.fin_length * bl)
            mpp = self._metres_per_pixel(centre)
            u0, u1, v0, v1 = self._bbox(centre, rb + self.pad_px * mpp)
            if ti.cast(self._cam[0], ti.i32) == 2 and ti.abs(self._cam3(12).dot(ez)) <= 1e-6:
                u1 = u0 - 1  # an orthographic view along the fin's plane sees only its edge
            for v in range(v0, v1 + 1):
                for u in range(u0, u1 + 1):
                    hit = 0
                    for s in range(n_sub):
                        if hit == 0:
                            px, py = self._sample(u, v, s)
                            o, d = self._ray_at(px, py)
                            hit = self._ray_hits_fin(o, d, c, centre, ex, ey, ez, bl, rb)
                    if hit == 1:
                        self.frames[e, v, u] = ti.u8(1)
        if k == 0:  # sub-pixel guarantee: the pixel of the fish's centre
            pu, pv, ok = self._project(pos)
            if ok == 1 and pu >= 0 and pv >= 0 and pu < self._cam[1] and pv < self._cam[2]:
                self.frames[e, ti.cast(pv, ti.i32), ti.cast(pu, ti.i32)] = ti.u8(1)

"""Binary fish-school silhouettes in Taichi, one kernel launch per batch of frames.

Each fish is the posed analytic body of :mod:`cbil_taichi.render.body` (an ellipsoid chain bending
with the swim wave and into turns, plus a forked tail fin). Rendering splats primitives: the kernel
runs in parallel over (environment, fish, primitive); each thread poses its primitive, bounds it
with a sphere, projects the sphere to a screen-space box (exact for the pinhole and orthographic
models, conservative for the fisheye), and tests the ray of every pixel centre in the box against
the exact primitive (ray-ellipsoid discriminant; ray-plane plus fork outline for the fin). Hits
write 1: several threads may write the same pixel, but they all write the same value, so the race
is benign. The frames are cleared by the same kernel before drawing.

Point sampling at pixel centres would make a fish smaller than a pixel flicker in and out, so the
pixel holding each fish's centre (its position) is always lit when that point is in view: distant
fish never vanish, and for larger fish that pixel lies inside the body anyway. Likewise body parts
thinner than ``min_width_px`` (default 1 pixel) are widened to it, so a fish under a pixel wide
draws as a connected line rather than dots (set 0 for exact point sampling). Fish whose
primitives are behind the camera or outside the view cost only the projection.

Camera parameters live in a small field (``set_camera`` switches cameras without recompiling; the
model is a run-time branch). As everywhere in this package: no ``from __future__ import annotations``
here (Taichi kernels need real annotations).
"""

import math

import numpy as np
import taichi as ti

from ..rigs.fish import FishRigParams
from ..rigs.swim import BAINBRIDGE_BEATS_PER_BODY_LENGTH, SwimParams
from .body import FIN_RADIUS_BL, BodyModel, amplitude_scale, build_body_model, turn_bend
from .cameras import PACKED_SIZE

NUM_CHANNELS = 12
"""Per-fish inputs of the array kernel: pos(3), quat(4), body length, phase, amplitude, bend, valid."""


def _as_env_array(value, shape, name, default=None, dtype=np.float32) -> np.ndarray:
    """Broadcast a scalar, [N] or [E, N] input to ``shape`` ([E, N])."""
    if value is None:
        value = default
    arr = np.asarray(value, dtype=dtype)
    try:
        return np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(f"{name} must broadcast to {shape}, got shape {arr.shape}") from None


@ti.data_oriented
class SilhouetteRenderer:
    """Draws up to ``num_envs`` frames of up to ``max_agents`` fish each per kernel launch.

    ``frames`` is a ``ti.u8`` field [num_envs, height, width] (1 = fish); :meth:`to_numpy` returns the
    frames of the last render as bool. The camera is resized to (width, height), its field of view or
    extent kept.
    """

    def __init__(self, num_envs: int, max_agents: int, camera, width: int = 64, height: int = 64,
                 body: BodyModel | None = None, swim: SwimParams = SwimParams(),
                 rig: FishRigParams = FishRigParams(), min_width_px: float = 1.0):
        if num_envs < 1 or max_agents < 1:
            raise ValueError(f"num_envs and max_agents must be >= 1, got {num_envs}, {max_agents}")
        self.num_envs = int(num_envs)
        self.max_agents = int(max_agents)
        self.width = int(width)
        self.height = int(height)
        self.body = build_body_model(rig=rig) if body is None else body
        self.swim = swim
        self.num_samples = self.body.num_samples
        self.num_primitives = self.body.num_primitives
        # Python floats become kernel constants (ti.static rejects dataclasses; read attributes directly)
        self.fin_base_x = float(self.body.fin_base_x)
        self.fin_length = float(self.body.fin_length)
        self.fin_notch = float(self.body.fin_notch)
        self.fin_half_span = float(self.body.fin_half_span)
        self.fin_radius = float(FIN_RADIUS_BL)
        self.tail_amplitude = float(swim.tail_amplitude)
        self.head_fraction = float(swim.head_amplitude_fraction)
        self.envelope_power = float(swim.envelope_power)
        self.wavenumber = float(2.0 * math.pi / swim.wavelength)
        self.bend_gain = float(swim.turn_bend_gain)
        self.max_bend = float(swim.max_bend)
        self.min_frequency = float(swim.min_frequency)
        self.slow_fraction = float(swim.slow_amplitude_fraction)
        self.full_amp_speed = float(swim.full_amplitude_speed)

        self.frames = ti.field(ti.u8, (self.num_envs, self.height, self.width))
        self._cam = ti.field(ti.f32, PACKED_SIZE)
        self._table = ti.field(ti.f32, (self.num_samples, 4))
        self._table.from_numpy(self.body.table())
        self._phase = ti.field(ti.f32, self.num_envs * self.max_agents)
        self._min_width = ti.field(ti.f32, ())
        self.min_width_px = min_width_px
        self._clock_school = None
        self._clock_step = 0
        self._last_count = 0
        self.camera = None
        self.set_camera(camera)

    # ------------------------------------------------------------------ set-up
    @property
    def min_width_px(self) -> float:
        """Thinnest drawn body part, in pixels: every ellipsoid semi-axis is widened to at least half
        of this many pixels at its distance, so a fish thinner than a pixel still draws a connected
        line instead of dots. 0 gives plain point sampling (exact silhouettes of the primitives)."""
        return self._min_width_value

    @min_width_px.setter
    def min_width_px(self, value: float) -> None:
        if not 0.0 <= float(value) <= 16.0:
            raise ValueError(f"min_width_px must be in [0, 16], got {value}")
        self._min_width_value = float(value)
        self._min_width[None] = float(value)

    def set_body(self, body: BodyModel) -> None:
        """Draw ``body`` from the next render on (another width or height profile, no recompilation); it must
        have the same number of ellipsoids and the same tail fin, which are compiled into the kernels."""
        same_fin = (float(body.fin_base_x), float(body.fin_length), float(body.fin_notch), float(body.fin_half_span)) \
            == (self.fin_base_x, self.fin_length, self.fin_notch, self.fin_half_span)
        if body.num_samples != self.num_samples or not same_fin:
            raise ValueError("set_body needs a body of the same ellipsoid count and tail fin; make a new renderer")
        self.body = body
        self._table.from_numpy(body.table())

    def set_camera(self, camera) -> None:
        """Use ``camera`` (any model) from the next render on; no recompilation."""
        if camera.width != self.width or camera.height != self.height:
            camera = camera.with_resolution(self.width, self.height)
        self.camera = camera
        self._cam.from_numpy(camera.packed())

    # ------------------------------------------------------------------ Taichi: camera
    @ti.func
    def _cam3(self, i):
        return ti.Vector([self._cam[i], self._cam[i + 1], self._cam[i + 2]])

    @ti.func
    def _ray(self, u, v):
        """World origin and unit direction of the ray through pixel (row v, column u)'s centre."""
        return self._ray_at(ti.cast(u, ti.f32) + 0.5, ti.cast(v, ti.f32) + 0.5)

    @ti.func
    def _ray_at(self, x, y):
        """World origin and unit direction of the ray through continuous image point (column x, row y)."""
        model = ti.cast(self._cam[0], ti.i32)
        eye = self._cam3(3)
        right, up, fwd = self._cam3(6), self._cam3(9), self._cam3(12)
        xx = (x - self._cam[17]) / self._cam[15]
        yy = -(y - self._cam[18]) / self._cam[16]
        o = eye
        d = fwd
        if model == 0:
            d = (fwd + right * xx + up * yy).normalized()
        elif model == 2:
            o = eye + right * xx + up * yy
        else:
            th = ti.sqrt(xx * xx + yy * yy)
            s = 1.0
            if th > 1e-7:
                s = ti.sin(th) / th
            d = right * (xx * s) + up * (yy * s) + fwd * ti.cos(th)
        return o, d

    @ti.func
    def _to_cam(self, p):
        w = p - self._cam3(3)
        return ti.Vector([w.dot(self._cam3(6)), w.dot(self._cam3(9)), w.dot(self._cam3(12))])

    @ti.func
    def _project(self, p):
        """Continuous pixel coordinates (u, v) of world point p and whether it is in front."""
        model = ti.cast(self._cam[0], ti.i32)
        pc = self._to_cam(p)
        fx, fy, cx, cy = self._cam[15], self._cam[16], self._cam[17], self._cam[18]
        u, v, ok = 0.0, 0.0, 0
        if model == 0:
            if pc[2] > self._cam[19]:
                u, v, ok = cx + fx * pc[0] / pc[2], cy - fy * pc[1] / pc[2], 1
        elif model == 2:
            if pc[2] > 0:
                u, v, ok = cx + fx * pc[0], cy - fy * pc[1], 1
        else:
            rho = ti.sqrt(pc[0] * pc[0] + pc[1] * pc[1])
            th = ti.atan2(rho, pc[2])
            if th < math.pi - 1e-4:
                ok = 1
                if rho > 1e-9:
                    u = cx + fx * th * pc[0] / rho
                    v = cy - fy * th * pc[1] / rho
                else:
                    u, v = cx, cy
        return u, v, ok

    @ti.func
    def _metres_per_pixel(self, c):
        """Size of a pixel's footprint at world point c (0 behind a pinhole)."""
        model = ti.cast(self._cam[0], ti.i32)
        pc = self._to_cam(c)
        mpp = 1.0 / self._cam[15]
        if model == 0:
            mpp = ti.max(pc[2], 0.0) / self._cam[15]
        elif model == 1:
            mpp = pc.norm() / self._cam[15]
        return mpp

    @ti.func
    def _bbox(self, c, r):
        """Inclusive pixel ranges (u0, u1, v0, v1) whose centres may see the sphere (c, r); empty if u0 > u1."""
        model = ti.cast(self._cam[0], ti.i32)
        pc = self._to_cam(c)
        x, y, z = pc[0], pc[1], pc[2]
        fx, fy, cx, cy, near = self._cam[15], self._cam[16], self._cam[17], self._cam[18], self._cam[19]
        w, h = self._cam[1], self._cam[2]
        lo_u, hi_u, lo_v, hi_v = 0.0, w, 0.0, h
        visible = 1
        if model == 0:
            if z + r <= near:
                visible = 0
            elif z - r > near:
                den = z * z - r * r
                sx = ti.sqrt(ti.max(x * x + den, 0.0))
                sy = ti.sqrt(ti.max(y * y + den, 0.0))
                lo_u = cx + fx * (x * z - r * sx) / den
                hi_u = cx + fx * (x * z + r * sx) / den
                lo_v = cy - fy * (y * z + r * sy) / den
                hi_v = cy - fy * (y * z - r * sy) / den
        elif model == 2:
            if z + r <= 0:
                visible = 0
            else:
                lo_u, hi_u = cx + fx * (x - r), cx + fx * (x + r)
                lo_v, hi_v = cy - fy * (y + r), cy - fy * (y - r)
        else:
            dist = pc.norm()
            if dist > r:
                rho = ti.sqrt(x * x + y * y)
                th = ti.atan2(rho, z)
                al = ti.asin(r / dist)
                if th <= al:  # the optical axis is inside the cone: a disc about the image centre
                    rad = fx * (th + al)
                    lo_u, hi_u, lo_v, hi_v = cx - rad, cx + rad, cy - rad, cy + rad
                elif th + al < math.pi and ti.sin(al) < ti.sin(th):
                    dphi = ti.asin(ti.sin(al) / ti.sin(th))
                    half = ti.max(fx * al + fx * th * (1.0 - ti.cos(dphi)), fx * (th + al) * ti.sin(dphi))
                    uc = cx + fx * th * x / rho
                    vc = cy - fy * th * y / rho
                    lo_u, hi_u, lo_v, hi_v = uc - half, uc + half, vc - half, vc + half
        u0, u1, v0, v1 = 0, -1, 0, -1
        if visible == 1:
            u0 = ti.max(ti.cast(ti.ceil(ti.max(lo_u, -1.0) - 0.5), ti.i32), 0)
            u1 = ti.min(ti.cast(ti.floor(ti.min(hi_u, w + 1.0) - 0.5), ti.i32), ti.cast(w, ti.i32) - 1)
            v0 = ti.max(ti.cast(ti.ceil(ti.max(lo_v, -1.0) - 0.5), ti.i32), 0)
            v1 = ti.min(ti.cast(ti.floor(ti.min(hi_v, h + 1.0) - 0.5), ti.i32), ti.cast(h, ti.i32) - 1)
        return u0, u1, v0, v1

    # ------------------------------------------------------------------ Taichi: body
    @ti.func
    def _wave(self, x, phase, amp, bend):
        """Spine offset h(x) along body +Z and its slope, in body lengths (see body.wave)."""
        s = ti.min(ti.max(0.5 - x, 0.0), 1.0)
        c0 = self.head_fraction
        sp = ti.pow(s, self.envelope_power - 1.0)
        env = self.tail_amplitude * (c0 + (1.0 - c0) * sp * s)
        denv = self.tail_amplitude * (1.0 - c0) * self.envelope_power * sp
        arg = self.wavenumber * s - phase
        sn, cs = ti.sin(arg), ti.cos(arg)
        h = amp * env * sn - 0.5 * bend * x * x
        dh = -amp * (denv * sn + env * self.wavenumber * cs) - bend * x
        return h, dh

    @ti.func
    def _pose(self, k, pos, q, bl, phase, amp, bend):
        """Primitive k of one fish posed in the world: its centre and its spine-tangent, dorsal and
        lateral axes (k == num_samples is the caudal fin)."""
        qn = q.normalized()
        qw, qx, qy, qz = qn[0], qn[1], qn[2], qn[3]
        rot = ti.Matrix([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)]])
        is_fin = k == self.num_samples
        x = self.fin_base_x
        if not is_fin:
            x = self._table[k, 0]
        h, dh = self._wave(x, phase, amp, bend)
        inv = 1.0 / ti.sqrt(1.0 + dh * dh)
        c = pos + rot @ ti.Vector([x * bl, 0.0, h * bl])
        ex = rot @ ti.Vector([inv, 0.0, dh * inv])   # spine tangent (towards the head)
        ey = rot @ ti.Vector([0.0, 1.0, 0.0])        # dorsal
        ez = rot @ ti.Vector([-dh * inv, 0.0, inv])  # lateral (right)
        return c, ex, ey, ez

    @ti.func
    def _ray_hits_body(self, o, d, c, ex, ey, ez, sa, sb, sc, rb):
        """1 if the ray o + t d (t > 0) meets the ellipsoid of semi-axes (sa, sb, sc) along (ex, ey, ez)
        about c (rb: its bounding radius), else 0."""
        hit = 0
        t0 = (c - o).dot(d)
        if t0 + rb > 0:
            # start the ray just before the ellipsoid: a far eye would cost the quadratic its precision
            w = o + d * ti.max(t0 - 2.0 * rb, 0.0) - c
            ol = ti.Vector([w.dot(ex) / sa, w.dot(ey) / sb, w.dot(ez) / sc])
            dl = ti.Vector([d.dot(ex) / sa, d.dot(ey) / sb, d.dot(ez) / sc])
            qa = dl.dot(dl)
            qb = ol.dot(dl)
            disc = qb * qb - qa * (ol.dot(ol) - 1.0)
            if disc >= 0:
                if ti.sqrt(disc) - qb > 0:  # the far intersection is ahead of the eye
                    hit = 1
        return hit

    @ti.func
    def _ray_hits_fin(self, o, d, c, centre, ex, ey, ez, bl, rb):
        """1 if the ray o + t d (t > 0) meets the caudal fin (in the plane through c normal to ez, its
        outline from fin_length, fin_notch and fin_half_span; centre and rb bound it), else 0."""
        hit = 0
        t0 = (centre - o).dot(d)
        den = d.dot(ez)
        if t0 + rb > 0 and ti.abs(den) > 1e-6:
            o2 = o + d * ti.max(t0 - 2.0 * rb, 0.0)
            t = (c - o2).dot(ez) / den
            if t > 0:
                p = o2 + d * t - c
                fu = -p.dot(ex) / bl
                fv = ti.abs(p.dot(ey)) / (bl * self.fin_half_span)
                lead = self.fin_length * fv * fv
                trail = ti.max(self.fin_notch + (self.fin_length - self.fin_notch) * ti.pow(fv, 0.6), lead)
                if fv <= 1.0 and fu >= lead and fu <= trail:
                    hit = 1
        return hit

    @ti.func
    def _draw(self, e, k, pos, q, bl, phase, amp, bend):
        """Pose primitive k of one fish and light the pixels of frame e it covers."""
        is_fin = k == self.num_samples
        c, ex, ey, ez = self._pose(k, pos, q, bl, phase, amp, bend)
        if not is_fin:
            sa, sb, sc = self._table[k, 1] * bl, self._table[k, 2] * bl, self._table[k, 3] * bl
            if self._min_width[None] > 0:
                half = 0.5 * self._min_width[None] * self._metres_per_pixel(c)
                sa, sb, sc = ti.max(sa, half), ti.max(sb, half), ti.max(sc, half)
            rb = ti.max(sa, ti.max(sb, sc))
            u0, u1, v0, v1 = self._bbox(c, rb)
            for v in range(v0, v1 + 1):
                for u in range(u0, u1 + 1):
                    o, d = self._ray(u, v)
                    if self._ray_hits_body(o, d, c, ex, ey, ez, sa, sb, sc, rb) == 1:
                        self.frames[e, v, u] = ti.u8(1)
        else:
            rb = self.fin_radius * bl
            centre = c - ex * (0.5 * self.fin_length * bl)
            u0, u1, v0, v1 = self._bbox(centre, rb)
            for v in range(v0, v1 + 1):
                for u in range(u0, u1 + 1):
                    o, d = self._ray(u, v)
                    if self._ray_hits_fin(o, d, c, centre, ex, ey, ez, bl, rb) == 1:
                        self.frames[e, v, u] = ti.u8(1)
        if k == 0:  # sub-pixel guarantee: the pixel of the fish's centre
            pu, pv, ok = self._project(pos)
            if ok == 1 and pu >= 0 and pv >= 0 and pu < self._cam[1] and pv < self._cam[2]:
                self.frames[e, ti.cast(pv, ti.i32), ti.cast(pu, ti.i32)] = ti.u8(1)

    @ti.func
    def _clear(self, n_env):
        for e, v, u in ti.ndrange(n_env, self.height, self.width):
            self.frames[e, v, u] = ti.u8(0)

    # ------------------------------------------------------------------ Taichi: kernels
    @ti.kernel
    def _render_packed(self, fish: ti.types.ndarray(dtype=ti.f32, ndim=3), n_env: ti.i32, n_fish: ti.i32):
        self._clear(n_env)
        for e, i, k in ti.ndrange(n_env, n_fish, self.num_primitives):
            if fish[e, i, 11] > 0.5:
                pos = ti.Vector([fish[e, i, 0], fish[e, i, 1], fish[e, i, 2]])
                q = ti.Vector([fish[e, i, 3], fish[e, i, 4], fish[e, i, 5], fish[e, i, 6]])
                self._draw(e, k, pos, q, fish[e, i, 7], fish[e, i, 8], fish[e, i, 9], fish[e, i, 10])

    @ti.kernel
    def _render_fields(self, pos: ti.template(), quat: ti.template(), body_length: ti.template(),
                       speed: ti.template(), turn_rate: ti.template(), phases: ti.types.ndarray(dtype=ti.f32, ndim=1),
                       copy: ti.i32, elapsed: ti.f32, max_freq: ti.f32, n_env: ti.i32, n_fish: ti.i32):
        for j in range(n_env * n_fish):  # swim clock: (copy, then) advance by the elapsed time
            ph = self._phase[j]
            if copy == 1:
                ph = phases[j]
            f = (speed[j] / body_length[j] + 1.0) / BAINBRIDGE_BEATS_PER_BODY_LENGTH  # rigs.swim.tail_beat_frequency
            f = ti.min(ti.max(f, self.min_frequency), max_freq)
            ph += 2.0 * math.pi * f * elapsed
            self._phase[j] = ph - 2.0 * math.pi * ti.floor(ph / (2.0 * math.pi))
        self._clear(n_env)
        for e, i, k in ti.ndrange(n_env, n_fish, self.num_primitives):
            j = e * n_fish + i
            bl = body_length[j]
            amp = 1.0
            if self.full_amp_speed > 0:
                r = ti.min(ti.max(speed[j] / (self.full_amp_speed * bl), 0.0), 1.0)
                amp = self.slow_fraction + (1.0 - self.slow_fraction) * r * r * (3.0 - 2.0 * r)
            bend = ti.min(ti.max(self.bend_gain * turn_rate[j], -self.max_bend), self.max_bend)
            self._draw(e, k, pos[j], quat[j], bl, self._phase[j], amp, bend)

    # ------------------------------------------------------------------ Python API
    def to_numpy(self) -> np.ndarray:
        """bool [E, H, W] frames of the last render (E = the environments it drew)."""
        return self.frames.to_numpy()[: self._last_count].view(bool)

    def render_school(self, school, phases=None) -> np.ndarray:
        """Frames [school.num_envs, H, W] (bool) of a :class:`~cbil_taichi.sim.school.School`, read
        straight from its fields (one kernel launch plus the copy out).

        ``phases`` [E*N] sets the swim phases. Without it the renderer keeps a swim clock per agent:
        started at ``school.variation.phase_offsets`` (zeros without one) and advanced on every call
        by 2 pi f(speed) * (steps since the last call) * dt, f the Bainbridge tail-beat frequency;
        exact when called every step, approximate (current speed held) when called sparsely.
        The amplitude follows speed, the turn bend the school's turn rates.
        """
        e, n = school.num_envs, school.agents_per_env
        if e > self.num_envs or n > self.max_agents:
            raise ValueError(f"school of {e} envs x {n} agents exceeds the renderer's "
                             f"{self.num_envs} x {self.max_agents}; make a larger SilhouetteRenderer")
        max_freq = min(float(self.swim.max_frequency), 0.4 / float(school.dt))
        if phases is not None:
            ph = np.ascontiguousarray(np.asarray(phases, np.float64).reshape(e * n) % (2 * math.pi), np.float32)
            copy, elapsed = 1, 0.0
            self._clock_school = None
        elif (self._clock_school is not school or school.step_count < self._clock_step):
            offsets = getattr(getattr(school, "variation", None), "phase_offsets", None)
            ph = np.zeros(e * n, np.float32) if offsets is None else np.ascontiguousarray(offsets, np.float32)
            copy, elapsed = 1, school.step_count * float(school.dt)
            self._clock_school = school
        else:
            ph = np.zeros(1, np.float32)
            copy, elapsed = 0, (school.step_count - self._clock_step) * float(school.dt)
        self._clock_step = school.step_count
        self._render_fields(school.pos, school.quat, school.body_length, school.speed, school.turn_rate,
                            ph, copy, elapsed, max_freq, e, n)
        self._last_count = e
        return self.to_numpy()

    def pack(self, positions, quats, body_lengths, phases=None, turn_rates=None, valid=None,
             speeds=None, amplitudes=None) -> np.ndarray:
        """float32 [E, N, 12] kernel input from numpy arrays (see :meth:`render_arrays`)."""
        pos = np.asarray(positions, np.float32)
        if pos.ndim == 2:
            pos = pos[None]
        if pos.ndim != 3 or pos.shape[-1] != 3:
            raise ValueError(f"positions must be [E, N, 3], got shape {pos.shape}")
        e, n = pos.shape[:2]
        if n > self.max_agents:
            raise ValueError(f"{n} fish per frame exceed max_agents = {self.max_agents}")
        shape = (e, n)
        q = np.asarray(quats, np.float32)
        q = np.broadcast_to(q, shape + (4,)) if q.ndim <= 3 else q
        if q.shape != shape + (4,):
            raise ValueError(f"quats must be [E, N, 4] (w, x, y, z), got shape {q.shape}")
        bl = _as_env_array(body_lengths, shape, "body_lengths")
        out = np.empty(shape + (NUM_CHANNELS,), np.float32)
        ok = np.all(np.isfinite(pos), -1) & np.all(np.isfinite(q), -1) & np.isfinite(bl) & (bl > 0)
        ok &= np.linalg.norm(np.nan_to_num(q), axis=-1) > 1e-6
        if valid is not None:
            ok &= _as_env_array(valid, shape, "valid", dtype=bool)
        out[..., 0:3] = np.where(ok[..., None], pos, 0.0)
        out[..., 3:7] = np.where(ok[..., None], q, np.float32([1, 0, 0, 0]))
        out[..., 7] = np.where(ok, bl, 1.0)
        ph = _as_env_array(phases, shape, "phases", default=0.0, dtype=np.float64)
        out[..., 8] = np.nan_to_num(np.mod(ph, 2 * math.pi))
        if amplitudes is not None:
            out[..., 9] = np.nan_to_num(_as_env_array(amplitudes, shape, "amplitudes"), nan=1.0)
        elif speeds is None:
            out[..., 9] = 1.0
        else:
            sp = _as_env_array(speeds, shape, "speeds")
            out[..., 9] = np.nan_to_num(amplitude_scale(sp, out[..., 7], self.swim), nan=1.0)
        tr = _as_env_array(turn_rates, shape, "turn_rates", default=0.0)
        out[..., 10] = np.nan_to_num(turn_bend(tr, self.swim))
        out[..., 11] = ok
        return out

    def render_packed(self, packed: np.ndarray) -> np.ndarray:
        """Frames bool [E, H, W] of a :meth:`pack` result; batches of num_envs per kernel launch."""
        packed = np.ascontiguousarray(packed, np.float32)
        e, n = packed.shape[:2]
        if e <= self.num_envs:
            self._render_packed(packed, e, n)
            self._last_count = e
            return self.to_numpy()
        out = np.empty((e, self.height, self.width), bool)
        for s in range(0, e, self.num_envs):
            chunk = packed[s:s + self.num_envs]
            self._render_packed(np.ascontiguousarray(chunk), len(chunk), n)
            self._last_count = len(chunk)
            out[s:s + len(chunk)] = self.to_numpy()
        return out

    def render_arrays(self, positions, quats, body_lengths, phases=None, turn_rates=None, valid=None,
                      speeds=None, amplitudes=None) -> np.ndarray:
        """Frames bool [E, H, W] of fish given as numpy arrays.

        positions [E, N, 3] metres; quats [E, N, 4] (w, x, y, z) body -> world; body_lengths scalar,
        [N] or [E, N]; phases [E, N] swim phases in rad (default 0); turn_rates [E, N] rad/s (default
        0, no bend); valid [E, N] bool (default all; NaN positions are invalid anyway); speeds [E, N]
        m/s (optional: scales the wave amplitude like the swim cycle; default full amplitude);
        amplitudes [E, N] sets that factor directly (0 = a straight fish; overrides speeds).
        E may exceed num_envs (rendered in batches of num_envs).
        """
        return self.render_packed(self.pack(positions, quats, body_lengths, phases, turn_rates, valid, speeds,
                                            amplitudes))

    def render_sequence(self, positions, quats, body_lengths, phases=None, turn_rates=None, valid=None,
                        speeds=None, amplitudes=None) -> np.ndarray:
        """Frames of arrays with a leading time axis: positions [F, N, 3] -> bool [F, H, W], or
        [F, E, N, 3] -> [F, E, H, W]. Frames are drawn as environments, num_envs per kernel launch.
        Other inputs broadcast against positions' leading axes (e.g. body_lengths [N])."""
        pos = np.asarray(positions, np.float32)
        if pos.ndim not in (3, 4) or pos.shape[-1] != 3:
            raise ValueError(f"positions must be [F, N, 3] or [F, E, N, 3], got shape {pos.shape}")
        lead = pos.shape[:-2]
        n = pos.shape[-2]
        flat = int(np.prod(lead))

        def flatten(a, last=()):
            if a is None:
                return None
            a = np.asarray(a)
            return np.broadcast_to(a, lead + (n,) + last).reshape((flat, n) + last)

        frames = self.render_arrays(pos.reshape(flat, n, 3), flatten(quats, (4,)), flatten(body_lengths),
                                    flatten(phases), flatten(turn_rates), flatten(valid), flatten(speeds),
                                    flatten(amplitudes))
        return frames.reshape(lead + (self.height, self.width))

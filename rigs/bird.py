"""Procedural bird rig: body, neck and head with a beak, two wings (shoulder, elbow, wrist), a tail fan
and two legs (hip, ankle, foot), skinned, in the body frame at body length 1 (bill tip to tail tip).

Body frame as every rig here: +X head, +Y dorsal, +Z right wing, origin at the body centre. The rest
pose is the glide pose: wings spread flat along +-Z, legs hanging straight down, every joint
unrotated (rigs/flap.py poses it). Joint paths::

    root                              body centre
    root/neck, root/neck/head         neck base, head (the beak is rigid on the head)
    root/tail                         tail base (the fan is rigid on it)
    root/shoulder_r/elbow_r/wrist_r   right wing (+Z); the hand runs from the wrist to the tip
    root/shoulder_l/elbow_l/wrist_l   left wing (-Z)
    root/hip_r/ankle_r/foot_r         right leg: the foot joint is the point that stands on the ground
    root/hip_l/ankle_l/foot_l         left leg
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .rig import Rig

SIDES = (("r", 1.0), ("l", -1.0))


@dataclasses.dataclass(frozen=True)
class BirdRigParams:
    """Shape of a procedural bird at body length 1 (all lengths in body lengths)."""

    wing_span: float = 2.1
    """Tip-to-tip span of the spread wings (a jackdaw: 0.7 m over 0.33 m)."""
    wing_chord: float = 0.36
    """Chord of the wing at the shoulder; the hand tapers to ``tip_chord`` of it at the rounded tip."""
    tip_chord: float = 0.6
    """Chord at the wing tip over the chord at the shoulder: about 0.6 a broad rounded hand, 0.15 a pointed,
    triangular wing (a starling's)."""
    wing_sweep: float = 0.05
    """How far the leading edge at the tip lies behind the shoulder's, body lengths."""
    primaries: int = 0
    """Separated primary feathers at the wing tip (a corvid's 'fingers', 4-6), 0 for a closed tip."""
    slot_depth: float = 0.4
    """How far the slots between the primaries reach in from the tip, as a share of the hand's length."""
    body_height: float = 0.2
    """Largest dorsal-to-ventral height of the body."""
    body_width: float = 0.2
    """Largest width of the body."""
    neck_length: float = 0.12
    """Neck base to head joint."""
    head_size: float = 0.11
    """Diameter of the head."""
    beak_length: float = 0.07
    """Beak, from the front of the head to the tip."""
    tail_length: float = 0.32
    """Tail base to the tip of the closed tail fan."""
    tail_width: float = 0.22
    """Width of the tail fan at its tip."""
    leg_length: float = 0.26
    """Hip to foot, straight (two equal segments: tibia to the ankle, tarsus to the foot)."""
    segments: int = 16
    """Mesh resolution: sections along the body and the wing, vertices around a section."""

    def __post_init__(self) -> None:
        for field in ("wing_span", "wing_chord", "body_height", "body_width", "neck_length", "head_size",
                      "beak_length", "tail_length", "tail_width", "leg_length"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value <= 5.0:
                raise ValueError(f"{field} = {value!r} must be a number in (0, 5]")
        if not isinstance(self.segments, int) or not 6 <= self.segments <= 64:
            raise ValueError(f"segments = {self.segments!r} must be an integer in [6, 64]")
        for field, low, high in (("tip_chord", 0.05, 1.0), ("wing_sweep", 0.0, 0.5), ("slot_depth", 0.1, 0.8)):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ValueError(f"{field} = {value!r} must be a number in [{low}, {high}]")
        if isinstance(self.primaries, bool) or not isinstance(self.primaries, int) or not (
                self.primaries == 0 or 3 <= self.primaries <= 8):
            raise ValueError(f"primaries = {self.primaries!r} must be 0 (a closed tip) or an integer in [3, 8]")
        if self.wing_span <= self.body_width:
            raise ValueError(f"wing_span = {self.wing_span} must exceed body_width = {self.body_width}")
        if self.neck_length + self.head_size / 2 + self.beak_length >= 0.5 or self.tail_length >= 0.5:
            raise ValueError("neck_length + head_size / 2 + beak_length and tail_length must each stay "
                             "under half the body length (the bird is 1 long from bill to tail)")

    # joint positions in the rest pose (rig space)
    @property
    def neck_x(self) -> float:
        return 0.5 - self.beak_length - self.head_size / 2 - self.neck_length

    @property
    def head_x(self) -> float:
        return self.neck_x + self.neck_length

    @property
    def tail_x(self) -> float:
        return -0.5 + self.tail_length

    @property
    def shoulder(self) -> np.ndarray:
        """Right shoulder (x, y, z); the left one mirrors z."""
        return np.array([0.08, 0.3 * self.body_height, 0.4 * self.body_width])

    @property
    def wing_segments(self) -> tuple[float, float, float]:
        """Lengths of arm (shoulder to elbow), forearm (elbow to wrist) and hand (wrist to tip)."""
        half = self.wing_span / 2 - self.shoulder[2]
        return (0.25 * half, 0.3 * half, 0.45 * half)

    @property
    def hip(self) -> np.ndarray:
        return np.array([-0.02, -0.25 * self.body_height, 0.25 * self.body_width])

    @property
    def ground_clearance(self) -> float:
        """Height of the body centre over the feet with the legs straight."""
        return -float(self.hip[1]) + self.leg_length


def _ring_loft(xs, centres_y, half_h, half_w, n):
    """A closed loft of elliptic sections; caps at both ends. Returns (verts, faces)."""
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    verts, faces = [], []
    m = len(xs)
    for i in range(m):
        for a in ang:
            verts.append((xs[i], centres_y[i] + half_h[i] * np.sin(a), half_w[i] * np.cos(a)))
    for i in range(m - 1):
        for k in range(n):
            a, b = i * n + k, i * n + (k + 1) % n
            c, d = a + n, b + n
            faces += [(a, c, b), (b, c, d)]
    start = len(verts)
    verts.append((xs[0], centres_y[0], 0.0))
    verts.append((xs[-1], centres_y[-1], 0.0))
    for k in range(n):
        faces.append((start, k, (k + 1) % n))  # caps wound as the sections next to them
        faces.append((start + 1, (m - 1) * n + (k + 1) % n, (m - 1) * n + k))
    return np.asarray(verts, np.float64), np.asarray(faces, np.int64)


def _plate(outline_a, outline_b, thickness):
    """A thin closed plate between two edges sampled at the same parameters [K, 3] (leading and trailing
    edge of a wing, or the two sides of a tail), thickened along +-Y. Returns (verts, faces)."""
    k = len(outline_a)
    top = np.concatenate([outline_a, outline_b]) + [0.0, thickness / 2, 0.0]
    bottom = np.concatenate([outline_a, outline_b]) - [0.0, thickness / 2, 0.0]
    verts = np.concatenate([top, bottom])
    faces = []
    n2 = 2 * k
    for i in range(k - 1):
        a, b, c, d = i, i + 1, k + i, k + i + 1  # top: a-b on edge A, c-d on edge B
        faces += [(a, c, b), (b, c, d)]
        faces += [(n2 + a, n2 + b, n2 + c), (n2 + b, n2 + d, n2 + c)]
        # rims along edge A and edge B
        faces += [(a, b, n2 + a), (b, n2 + b, n2 + a)]
        faces += [(c, n2 + c, d), (d, n2 + c, n2 + d)]
    for i, flip in ((0, False), (k - 1, True)):  # end rims, facing out at either end
        a, c = i, k + i
        rim = [(a, n2 + a, c), (c, n2 + a, n2 + c)]
        faces += [f[::-1] for f in rim] if flip else rim
    return verts, np.asarray(faces, np.int64)


def _box_segment(p0, p1, half):
    """A square-section rod from p0 to p1 (legs)."""
    axis = np.asarray(p1, float) - np.asarray(p0, float)
    axis /= np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(axis, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    corners = [(+1, +1), (-1, +1), (-1, -1), (+1, -1)]
    verts = [np.asarray(p, float) + half * (a * u + b * v) for p in (p0, p1) for a, b in corners]
    faces = []
    for k in range(4):
        a, b = k, (k + 1) % 4
        faces += [(a, b, 4 + a), (b, 4 + b, 4 + a)]
    faces += [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7)]
    return np.asarray(verts), np.asarray(faces, np.int64)


def _oriented(verts, faces):
    import trimesh

    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _joints(p: BirdRigParams) -> tuple[list[str], np.ndarray]:
    """Joint paths and rest positions (rig space)."""
    names = ["root", "root/neck", "root/neck/head", "root/tail"]
    pos = [np.zeros(3), np.array([p.neck_x, 0.02, 0.0]), np.array([p.head_x, 0.05, 0.0]),
           np.array([p.tail_x, 0.02, 0.0])]
    arm, fore, _ = p.wing_segments
    for s, sign in SIDES:
        sh = p.shoulder * [1.0, 1.0, sign]
        names += [f"root/shoulder_{s}", f"root/shoulder_{s}/elbow_{s}", f"root/shoulder_{s}/elbow_{s}/wrist_{s}"]
        pos += [sh, sh + [0.0, 0.0, sign * arm], sh + [0.0, 0.0, sign * (arm + fore)]]
    for s, sign in SIDES:
        hip = p.hip * [1.0, 1.0, sign]
        names += [f"root/hip_{s}", f"root/hip_{s}/ankle_{s}", f"root/hip_{s}/ankle_{s}/foot_{s}"]
        pos += [hip, hip - [0.0, p.leg_length / 2, 0.0], hip - [0.0, p.leg_length, 0.0]]
    return names, np.asarray(pos)


def _wing_outline(p: BirdRigParams, t: np.ndarray, sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Leading and trailing edge points [K, 3] of a wing at span fractions ``t`` (0 shoulder, 1 tip)."""
    sh = p.shoulder * [1.0, 1.0, sign]
    total = sum(p.wing_segments)
    chord = p.wing_chord * (1.0 - (1.0 - p.tip_chord) * t ** 1.5)
    tip = np.clip((t - 0.85) / 0.15, 0.0, 1.0)
    chord = chord * np.sqrt(np.maximum(1.0 - tip ** 2, 0.04))  # round the tip
    lead_x = sh[0] + 0.25 * p.wing_chord - p.wing_sweep * t
    lead = np.stack([lead_x, np.full_like(t, sh[1]), sh[2] + sign * t * total], 1)
    return lead, lead - np.stack([chord, np.zeros_like(t), np.zeros_like(t)], 1)


def _primaries(p: BirdRigParams, sign: float, slot: float, k: int = 8):
    """The separated primaries of a slotted wing tip: ``p.primaries`` thin feathers from the hand's end at span
    fraction ``slot``, fanned from a little forward (the outermost) to swept back, the middle ones reaching the
    full span, with open slots between their rounded tips. Returns (verts, faces) of separate closed plates."""
    total = sum(p.wing_segments)
    lead, trail = _wing_outline(p, np.array([slot]), sign)
    chord = float(lead[0, 0] - trail[0, 0])
    reach = (1.0 - slot) * total  # from the hand's end out to the wing's span
    m = p.primaries
    verts, faces = [], []
    for i in range(m):
        f = i / (m - 1)  # 0 the leading (outermost) primary, 1 the innermost
        angle = np.radians(6.0 - 36.0 * f)  # fanned: forward of straight out to swept back
        length = reach * (1.0 - 0.5 * (f - 0.3) ** 2) / np.cos(angle)  # the longest a third of the way back
        root = lead[0] - [(0.06 + 0.8 * f) * chord, 0.0, sign * 0.03 * total]  # inside the hand's end
        along = np.array([np.sin(angle), 0.0, sign * np.cos(angle)])
        across = np.array([np.cos(angle), 0.0, -sign * np.sin(angle)])  # towards the leading side
        s = np.linspace(0.0, 1.0, k)
        half = 0.5 * 0.9 * chord / m * (1.0 - 0.45 * s) * np.sqrt(np.maximum(1.0 - s ** 4, 0.03))
        centre = root + (length + 0.03 * total) * s[:, None] * along
        v, fc = _plate(centre + half[:, None] * across, centre - half[:, None] * across, 0.012)
        faces.append(fc + sum(len(x) for x in verts))
        verts.append(v)
    return np.concatenate(verts), np.concatenate(faces)


def _wing(p: BirdRigParams, sign: float, n: int):
    """A wing plate along +-Z from the shoulder: leading edge straight (swept back by ``wing_sweep``), chord
    tapering to ``tip_chord``, the tip rounded; with ``primaries``, the hand ends ``slot_depth`` of its length
    short of the tip and separate primary feathers (:func:`_primaries`) make up the rest."""
    arm, fore, hand = p.wing_segments
    total = arm + fore + hand
    if p.primaries == 0:
        t = np.linspace(0.0, 1.0, 2 * n)
        return _plate(*_wing_outline(p, t, sign), 0.02), t * total
    slot = 1.0 - p.slot_depth * hand / total
    t = np.linspace(0.0, slot, 2 * n)
    pv, pf = _plate(*_wing_outline(p, t, sign), 0.02)
    fv, ff = _primaries(p, sign, slot)
    return (np.concatenate([pv, fv]), np.concatenate([pf, ff + len(pv)])), t * total


def _tail(p: BirdRigParams, n: int):
    t = np.linspace(0.0, 1.0, n)
    x = p.tail_x - t * p.tail_length
    half = 0.35 * p.body_width + t * (p.tail_width / 2 - 0.35 * p.body_width)
    y = np.full_like(t, 0.02)
    a = np.stack([x, y, half], 1)
    b = np.stack([x, y, -half], 1)
    return _plate(a, b, 0.015)


def _body(p: BirdRigParams, n: int):
    """Body from the tail base to the neck base, neck and head as one loft, pointed beak at the front."""
    x_back = p.tail_x - 0.04
    x_front = 0.5
    xs = np.linspace(x_back, x_front, 3 * n)
    h = np.zeros_like(xs)
    w = np.zeros_like(xs)
    y = np.zeros_like(xs)
    body = xs <= p.neck_x
    u = (xs[body] - x_back) / (p.neck_x - x_back)  # 0 tail base .. 1 neck
    prof = np.sin(np.pi * np.clip(0.15 + 0.8 * u, 0.0, 1.0)) ** 0.7
    h[body] = 0.5 * p.body_height * np.maximum(prof, 0.25)
    w[body] = 0.5 * p.body_width * np.maximum(prof, 0.3)
    neck = (xs > p.neck_x) & (xs <= p.head_x)
    v = (xs[neck] - p.neck_x) / p.neck_length
    h[neck] = 0.5 * (0.25 * p.body_height * (1 - v) + 0.8 * p.head_size * v)
    w[neck] = 0.5 * (0.3 * p.body_width * (1 - v) + 0.8 * p.head_size * v)
    y[neck] = 0.02 + 0.03 * v
    head = (xs > p.head_x) & (xs <= p.head_x + p.head_size / 2)
    r = (xs[head] - p.head_x) / (p.head_size / 2)
    h[head] = 0.5 * p.head_size * np.sqrt(np.maximum(1.0 - 0.6 * r ** 2, 0.0))
    w[head] = h[head] * 0.9
    y[head] = 0.05
    beak = xs > p.head_x + p.head_size / 2
    b = (xs[beak] - (p.head_x + p.head_size / 2)) / p.beak_length
    h[beak] = 0.5 * 0.4 * p.head_size * np.maximum(1.0 - b, 0.02)
    w[beak] = h[beak] * 0.8
    y[beak] = 0.045
    return _ring_loft(xs, y, h, w, n), xs


def _weights_along(coord, stops, joints, blend):
    """Two-joint weights along a chain: joint k owns [stops[k], stops[k+1]) and hands over linearly to
    joint k+1 within ``blend`` of stops[k+1]."""
    idx = np.zeros((len(coord), 4), np.int64)
    wts = np.zeros((len(coord), 4), np.float64)
    seg = np.clip(np.searchsorted(stops, coord, side="right") - 1, 0, len(joints) - 1)
    idx[:, 0] = np.asarray(joints)[seg]
    wts[:, 0] = 1.0
    for k in range(len(joints) - 1):
        near = (coord > stops[k + 1] - blend) & (coord < stops[k + 1] + blend)
        f = np.clip((coord[near] - (stops[k + 1] - blend)) / (2 * blend), 0.0, 1.0)
        idx[near, 0], idx[near, 1] = joints[k], joints[k + 1]
        wts[near, 0], wts[near, 1] = 1.0 - f, f
    return idx, wts


def build_bird_rig(params: BirdRigParams = BirdRigParams(), name: str = "bird") -> Rig:
    """Build a skinned bird rig (body with neck, head and beak; wings; tail; legs) at body length 1."""
    import trimesh

    p = params
    n = p.segments
    names, jpos = _joints(p)
    ji = {nm.rpartition("/")[2]: i for i, nm in enumerate(names)}
    (body_v, body_f), _ = _body(p, n)
    pieces = {"body": (body_v, body_f), "tail": _tail(p, max(4, n // 2))}
    spans = {}
    for s, sign in SIDES:
        (wv, wf), _ = _wing(p, sign, n)
        pieces[f"wing_{s}"] = (wv, wf)
    for s, sign in SIDES:
        hip = p.hip * [1.0, 1.0, sign]
        ankle = hip - [0.0, p.leg_length / 2, 0.0]
        foot = hip - [0.0, p.leg_length, 0.0]
        v1, f1 = _box_segment(hip, ankle, 0.012)
        v2, f2 = _box_segment(ankle, foot, 0.009)
        toe_v, toe_f = _box_segment(foot + [-0.03, 0.004, 0.0], foot + [0.07, 0.004, 0.0], 0.006)
        pieces[f"leg_{s}"] = (np.concatenate([v1, v2, toe_v]),
                              np.concatenate([f1, f2 + len(v1), toe_f + len(v1) + len(v2)]))
    meshes = {k: _oriented(*v) for k, v in pieces.items()}
    parts, start = [], 0
    for part_name, mesh in meshes.items():
        parts.append((part_name, start, start + len(mesh.vertices)))
        start += len(mesh.vertices)
    merged = trimesh.util.concatenate(list(meshes.values()))
    points = np.asarray(merged.vertices, np.float64)

    idx = np.zeros((len(points), 4), np.int64)
    wts = np.zeros((len(points), 4), np.float64)
    for part_name, a, b in parts:
        pts = points[a:b]
        if part_name == "body":
            stops = np.array([-1.0, p.tail_x + 0.04, p.neck_x, p.head_x - 0.01])
            i, w = _weights_along(pts[:, 0], stops, [ji["tail"], ji["root"], ji["neck"], ji["head"]], 0.035)
        elif part_name == "tail":
            i = np.full((len(pts), 4), ji["tail"]); w = np.zeros((len(pts), 4)); w[:, 0] = 1.0
        elif part_name.startswith("wing_"):
            s = part_name[-1]
            arm, fore, _ = p.wing_segments
            zs = np.abs(pts[:, 2]) - p.shoulder[2]
            stops = np.array([-1.0, arm, arm + fore])
            i, w = _weights_along(zs, stops, [ji[f"shoulder_{s}"], ji[f"elbow_{s}"], ji[f"wrist_{s}"]], 0.03)
            root = zs < 0.02  # the wing root blends into the body
            i[root, 1] = ji["root"]
            f = np.clip((0.02 - zs[root]) / 0.04, 0.0, 0.5)
            w[root, 1] = f * w[root, 0]
            w[root, 0] *= 1.0 - f
        else:
            s = part_name[-1]
            ys = p.hip[1] - pts[:, 1]
            stops = np.array([-1.0, p.leg_length / 2, p.leg_length - 0.005])
            i, w = _weights_along(ys, stops, [ji[f"hip_{s}"], ji[f"ankle_{s}"], ji[f"foot_{s}"]], 0.01)
        idx[a:b], wts[a:b] = i, w
    wts /= wts.sum(axis=1, keepdims=True)

    parents = [names.index(nm.rpartition("/")[0]) if "/" in nm else -1 for nm in names]
    rest_local = np.tile(np.eye(4), (len(names), 1, 1))
    bind_world = np.tile(np.eye(4), (len(names), 1, 1))
    for j, par in enumerate(parents):
        bind_world[j, 3, :3] = jpos[j]
        rest_local[j, 3, :3] = jpos[j] - (jpos[par] if par >= 0 else 0.0)
    return Rig(name=name, agent="bird", points=points, faces=np.asarray(merged.faces), normals=np.asarray(merged.vertex_normals),
               joint_names=tuple(names), rest_local=rest_local, bind_world=bind_world,
               joint_x=jpos[:, 0], skin_indices=idx, skin_weights=wts, parts=tuple(parts))

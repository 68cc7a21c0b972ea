"""A shot file: `cbil simulate shot.toml --out shot.usda` (docs/shots.md documents every field).

    [shot]          species, fish, seconds, fps, seed, preroll, start, decision_period, speed_variation (0-0.5),
                    speed_variation_s (s), avoid_obstacles
    [volume]        the cage: shape (box, cylinder, ring), width, length, depth, inner_width (m), surface
    [[schedule]]    start (s), behaviour (a task), controller (learned | rules | boids), blend (s), seed,
                    direction, speed (m/s, circling), prior (.npz), path (a [path]'s name), target =
                    [[t, x, y, z], ...] (a keyframed point to gather at), target_radius (m); the first starts at 0 s
    [path]          name, points = [[x, y, z], ...] (m, in the direction of travel), closed, speed (m/s),
                    width (m), follow (0-1); [[path]] for several, each with its own name
    [[predator]]    keys = [[t, x, y, z], ...] (s, m), radius, flight_distance, alert_distance (m), loop
    [[obstacle]]    mesh (.obj, .stl, .ply, .glb; closed), position = [x, y, z] (m), scale, yaw_deg,
                    keys = [[t, x, y, z, yaw_deg], ...] and loop (a moving mesh); or usd = "set.usda:/World/rock";
                    or floor = y (m) and normal (a floor plane)
    [obstacles]     usd = "set.usda" (every Mesh of an artist's set), prims = ["/World/rocks", ...]
    [path] usd, [[predator]] usd = "set.usda:/World/shark": the path's curve, the predator's keys from a USD set
    [[food]]        time (s), position = [x, y, z] (m), count, spread (m), sink_speed (m/s), bottom_seconds (s)
    [[group]]       name, species, fish, seed, behaviour + controller (+ any segment field) or [[group.schedule]],
                    start_position = [x, y, z] (m), flee (the school flees its fish: radius, flight_distance,
                    alert_distance as a [[predator]]'s), chase (its fish hunt the school: chase_target, chase_weight,
                    chase_speed m/s): another School in the same volume (groups.py)

Read and checked here into ShotSettings (shot.py runs it); every error names the file, the table and the
field, and nothing is written. Relative paths are relative to the shot file.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .config import TASKS, CageConfig, read_toml
from .controllers.registry import SHOT_CONTROLLERS
from .errors import UserError
from .shot import (STARTS, FloorSpec, FoodSpec, ObstacleSpec, PathSpec, PredatorSpec, ScheduleSegment,
                   SetObstacleSpec, ShotSettings)

SHOT_FIELDS = {"species": str, "fish": int, "seconds": (int, float), "fps": (int, float), "seed": int,
               "preroll": (int, float), "start": str, "decision_period": int, "speed_variation": (int, float),
               "speed_variation_s": (int, float), "avoid_obstacles": bool}
VOLUME_FIELDS = tuple(f.name for f in dataclasses.fields(CageConfig))
SEGMENT_FIELDS = ("start", "behaviour", "controller", "blend", "seed", "direction", "speed", "prior", "path", "target",
                  "target_radius")
PATH_FIELDS = ("name", "points", "usd", "closed", "speed", "width", "follow")
PREDATOR_FIELDS = ("keys", "usd", "radius", "flight_distance", "alert_distance", "loop")
OBSTACLE_FIELDS = ("mesh", "position", "scale", "yaw_deg", "keys", "loop", "usd", "floor", "normal")
SET_OBSTACLE_FIELDS = ("usd", "prims")
FOOD_FIELDS = ("time", "position", "count", "spread", "sink_speed", "bottom_seconds")
GROUP_FIELDS = ("name", "species", "fish", "seed", "schedule", "start_position", "flee", "radius", "flight_distance",
                "alert_distance", "chase", "chase_target", "chase_weight", "chase_speed") \
    + tuple(f for f in SEGMENT_FIELDS if f not in ("start", "blend", "seed"))
SECTIONS = ("shot", "volume", "schedule", "path", "predator", "obstacle", "obstacles", "food", "group")


def load_shot_file(path: str | Path, out: Path, preview: Path | None = None,
                   instancing: bool | None = None) -> ShotSettings:
    """The ShotSettings of the shot file at ``path``, written to ``out`` (and ``preview``)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"shot file {path} does not exist; give a .toml such as examples/shots/predator_pass.toml")
    where = f"shot file {path}"
    data = read_toml(path.read_bytes(), where)
    _known(data, SECTIONS, where, "section")
    shot = _table(data, "shot", where)
    _known(shot, SHOT_FIELDS, f"{where} [shot]")
    for key, kind in SHOT_FIELDS.items():
        if key in shot and (not isinstance(shot[key], kind) or isinstance(shot[key], bool) and kind is not bool):
            raise UserError(f"{where} [shot] {key} = {shot[key]!r}: give a {_kind(kind)}")
    if shot.get("start", "shot") not in STARTS:
        raise UserError(f"{where} [shot] start = {shot['start']!r}: give one of {', '.join(STARTS)}")
    volume = _table(data, "volume", where)
    _known(volume, VOLUME_FIELDS, f"{where} [volume]")
    paths = _paths(data.get("path", []), where, path.parent)
    segments = _schedule(data.get("schedule"), where, path.parent, {p.name for p in paths})
    predators = _predators(data.get("predator", []), where, path.parent)
    groups = _groups(data.get("group", []), where, path.parent, {p.name for p in paths}, shot.get("seed", 0))
    obstacles = _set_obstacles(_table(data, "obstacles", where), where, path.parent) \
        + _obstacles(data.get("obstacle", []), where, path.parent)
    food = _food(data.get("food", []), where)
    first = segments[0]
    settings = dict(out=out, preview=preview, instancing=instancing, task=first.task, controller=first.controller,
                    direction=first.direction, target_speed=first.target_speed, prior=first.prior,
                    schedule=tuple(segments), paths=tuple(paths), predators=tuple(predators),
                    obstacles=tuple(obstacles), sets=_sets_used(paths, predators, obstacles), food=tuple(food),
                    groups=tuple(groups))
    for key in ("species", "fish", "seconds", "fps", "seed", "preroll", "start", "decision_period",
                "speed_variation", "avoid_obstacles"):
        if key in shot:
            settings[key] = shot[key]
    if "speed_variation_s" in shot:
        settings["speed_variation_seconds"] = shot["speed_variation_s"]
    if volume:
        from .config import default_cage, load_species

        base = dataclasses.asdict(default_cage(load_species(shot.get("species", "tuna"))))
        try:
            settings["cage"] = CageConfig(**{**base, **volume})
        except (TypeError, ValueError, UserError) as exc:
            raise UserError(f"{where} [volume]: {exc}") from None
    try:
        result = ShotSettings(**settings)
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where}: {exc}") from None
    _check_food(result, where)
    return result


def _kind(kind) -> str:
    return {str: "string", int: "whole number", bool: "true or false"}.get(kind, "number")


def _table(data: dict, key: str, where: str) -> dict:
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise UserError(f"{where}: [{key}] must be a table")
    return table


def _known(table: dict, known, where: str, what: str = "field") -> None:
    unknown = [k for k in table if k not in known]
    if unknown:
        raise UserError(f"{where}: unknown {what} {unknown[0]!r}; known: {', '.join(known)}")


def _number(table: dict, key: str, default, where: str, low: float = 0.0):
    value = table.get(key, default)
    if value is None:
        return None
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value) or value < low:
        raise UserError(f"{where} {key} = {value!r}: give a number >= {low:g}")
    return float(value)


def _schedule(items, where: str, base: Path, path_names=frozenset()) -> list[ScheduleSegment]:
    if items is None:
        raise UserError(f"{where}: no [[schedule]]; add one, e.g. [[schedule]] start = 0, behaviour = \"circling\"")
    if not isinstance(items, list) or not items or not all(isinstance(i, dict) for i in items):
        raise UserError(f"{where}: write the schedule as [[schedule]] tables")
    segments = []
    for n, item in enumerate(items, start=1):
        label = f"{where} [[schedule]] #{n}"
        _known(item, SEGMENT_FIELDS, label)
        if "behaviour" not in item:
            raise UserError(f"{label} has no behaviour; add behaviour = one of {', '.join(TASKS)}")
        task = item["behaviour"]
        if task not in TASKS:
            raise UserError(f"{label} behaviour = {task!r}: give one of {', '.join(TASKS)}")
        controller = item.get("controller", "learned")
        if controller not in SHOT_CONTROLLERS:
            raise UserError(f"{label} controller = {controller!r}: give one of {', '.join(SHOT_CONTROLLERS)}")
        direction = item.get("direction", "clockwise")
        if direction not in ("clockwise", "counterclockwise"):
            raise UserError(f"{label} direction = {direction!r}: give \"clockwise\" or \"counterclockwise\"")
        if n == 1 and "seed" in item:
            raise UserError(f"{label} seed: the first segment runs on the shot's (or group's) seed; set that one")
        seed = item.get("seed", n - 1)  # the first segment's controller runs on the shot's seed
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise UserError(f"{label} seed = {seed!r}: give a whole number >= 0")
        prior = item.get("prior")
        if prior is not None:
            prior = (base / str(prior)).resolve()
            if not prior.is_file():
                raise UserError(f"{label} prior {prior} does not exist; check the path (relative to the shot file)")
        if "start" not in item and n > 1:
            raise UserError(f"{label} has no start; add start = seconds from the first frame")
        path_name = item.get("path")
        if path_name is not None and path_name not in path_names:
            known = ", ".join(sorted(path_names)) or "none: add a [path] table"
            raise UserError(f"{label} path = {path_name!r}: no [path] of that name (known: {known})")
        target = None
        if "target" in item:
            if task == "circling":
                raise UserError(f"{label} target: circling goes round the cage's centre (its prior was trained "
                                "so); gather at a moving point with behaviour = \"aggregation\"")
            target = _keys(item["target"], f"{label} target", "[[0, 0, -4, 0], [10, 3, -4, 2]]")
        segments.append(ScheduleSegment(start=_number(item, "start", 0.0, label), task=task, controller=controller,
                                        blend=_number(item, "blend", 0.0, label), seed=seed, direction=direction,
                                        target_speed=_number(item, "speed", 1.1, label, low=1e-6), prior=prior,
                                        path=path_name, target=target,
                                        target_radius=_number(item, "target_radius", 2.0, label, low=1e-6)))
    starts = [s.start for s in segments]
    if starts[0] != 0.0:
        raise UserError(f"{where} [[schedule]] #1 start = {starts[0]:g}: the first segment starts at 0")
    for n, (a, b) in enumerate(zip(starts, starts[1:]), start=2):
        if b <= a:
            raise UserError(f"{where} [[schedule]] #{n} start = {b:g}: times must increase ({a:g} before it); "
                            "put the segments in time order")
    return segments


def _tables(items, where: str, name: str, fields):
    """(label, table) of each ``[[name]]`` table, its fields checked against ``fields``."""
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise UserError(f"{where}: write {name}s as [[{name}]] tables")
    for n, item in enumerate(items, start=1):
        label = f"{where} [[{name}]] #{n}"
        _known(item, fields, label)
        yield label, item


def _rows(value, width: int):
    """``value`` as a finite float array [n, width] with n >= 1, or None."""
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 2 or arr.shape[1] != width or len(arr) == 0 or not np.isfinite(arr).all():
        return None
    return arr


def _keys(value, label: str, example: str) -> tuple:
    """Keyframe rows (time s, x, y, z m) with increasing times."""
    arr = _rows(value, 4)
    if arr is None:
        raise UserError(f"{label}: give rows [time s, x, y, z m], e.g. {example}")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise UserError(f"{label}: the times must increase")
    return tuple(map(tuple, arr))


def _paths(items, where: str, base: Path) -> list[PathSpec]:
    if isinstance(items, dict):  # one [path]: its name defaults to "path"
        items = [{"name": "path", **items}]
    out = []
    for label, item in _tables(items, where, "path", PATH_FIELDS):
        name = item.get("name")
        if not isinstance(name, str) or not name:
            raise UserError(f"{label} has no name; add name = \"reef\" and path = \"reef\" in the segments that use it")
        if any(p.name == name for p in out):
            raise UserError(f"{label} name = {name!r}: another path has that name; give each its own")
        if "usd" in item:
            points, curve_closed, source = _path_from_set(item, label, base)
        else:
            points, curve_closed, source = _rows(item.get("points"), 3), False, None
        if points is None or len(points) < 2:
            raise UserError(f"{label} points: give at least two [x, y, z] rows in metres, in the direction of travel")
        closed = item.get("closed", curve_closed)
        if not isinstance(closed, bool):
            raise UserError(f"{label} closed = {closed!r}: give true (a loop) or false")
        follow = _number(item, "follow", 0.6, label)
        if follow > 1.0:
            raise UserError(f"{label} follow = {follow:g}: give a weight from 0 to 1")
        try:
            spec = PathSpec(name, tuple(map(tuple, points)), closed=closed, speed=_number(item, "speed", 1.0, label, 1e-6),
                            width=_number(item, "width", 4.0, label, 1e-6), follow=follow, source=source)
            spec.rule()
        except ValueError as exc:
            raise UserError(f"{label} points: {exc}") from None
        out.append(spec)
    return out


def _predators(items, where: str, base: Path) -> list[PredatorSpec]:
    out = []
    for label, item in _tables(items, where, "predator", PREDATOR_FIELDS):
        if "usd" in item:
            arr = _predator_keys_from_set(item, label, base)
        else:
            arr = np.asarray(_keys(item.get("keys"), f"{label} keys", "[[0, -10, -4, 0], [20, 10, -4, 0]], or "
                                   "usd = \"set.usda:/World/shark\""))
        loop = item.get("loop", False)
        if not isinstance(loop, bool):
            raise UserError(f"{label} loop = {loop!r}: give true or false")
        flight, alert = _flight_distances(item, label)
        out.append(PredatorSpec(keys=tuple(map(tuple, arr)), radius=_number(item, "radius", 0.5, label),
                                flight_distance=flight, alert_distance=alert, loop=loop,
                                **({"source": _set_file(item["usd"], label, base)} if "usd" in item else {})))
    return out


def _flight_distances(item: dict, label: str) -> tuple:
    """(flight_distance, alert_distance or None) of a predator, the alert distance beyond the flight distance."""
    flight = _number(item, "flight_distance", 3.0, label, low=1e-6)
    alert = _number(item, "alert_distance", None, label, low=1e-6)
    if alert is not None and alert <= flight:
        raise UserError(f"{label} alert_distance = {alert:g} must exceed flight_distance = {flight:g}")
    return flight, alert


# -- groups (groups.py) ----------------------------------------------------------------------------


def _groups(items, where: str, base: Path, path_names, shot_seed: int) -> list:
    """[[group]] tables: each another School with its species, count and schedule."""
    from .behaviour.rules import CHASE_TARGETS
    from .config import load_species
    from .groups import GROUP_NAME, GroupSpec

    out = []
    for n, (label, item) in enumerate(_tables(items, where, "group", GROUP_FIELDS), start=1):
        name = item.get("name")
        if not isinstance(name, str) or not GROUP_NAME.match(name):
            raise UserError(f"{label} name = {name!r}: give each group a name of letters, digits and _ "
                            "(e.g. name = \"sharks\"; it names the group's file and prim)")
        if any(g.name == name for g in out):
            raise UserError(f"{label} name = {name!r}: another group has that name; give each its own")
        label = f"{where} [[group]] {name}"
        if "species" not in item:
            raise UserError(f"{label} has no species; add species = \"shark\" (a built-in name or a species .toml)")
        species = item["species"]
        if not isinstance(species, str):
            raise UserError(f"{label} species = {species!r}: give a built-in species name or a species .toml")
        try:
            load_species(species if not species.endswith(".toml") else str((base / species).resolve()))
        except UserError as exc:
            raise UserError(f"{label} species: {exc}") from None
        if species.endswith(".toml"):
            species = str((base / species).resolve())
        fish = item.get("fish")
        if not isinstance(fish, int) or isinstance(fish, bool) or fish < 1:
            raise UserError(f"{label} fish = {fish!r}: give the group's count, a whole number >= 1")
        seed = item.get("seed", shot_seed + n)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise UserError(f"{label} seed = {seed!r}: give a whole number >= 0")
        one = {k: v for k, v in item.items() if k in SEGMENT_FIELDS and k != "seed"}  # seed: the group's own
        if "schedule" in item and one:
            raise UserError(f"{label}: give {next(iter(one))} in its [[group.schedule]] tables, or drop the schedule")
        if "schedule" not in item and "behaviour" not in item:
            raise UserError(f"{label} has no behaviour; add behaviour = one of {', '.join(TASKS)} "
                            "(and controller), or [[group.schedule]] tables")
        schedule = _schedule(item["schedule"] if "schedule" in item else [one], label, base, path_names)
        start = item.get("start_position")
        if start is not None and (_rows([start], 3) is None):
            raise UserError(f"{label} start_position = {start!r}: give [x, y, z] in metres")
        flags = {}
        for key in ("flee", "chase"):
            flags[key] = item.get(key, False)
            if not isinstance(flags[key], bool):
                raise UserError(f"{label} {key} = {flags[key]!r}: give true or false")
        target = item.get("chase_target", "nearest")
        if target not in CHASE_TARGETS:
            raise UserError(f"{label} chase_target = {target!r}: give one of {', '.join(CHASE_TARGETS)}")
        weight = _number(item, "chase_weight", 0.8, label)
        if weight > 1.0:
            raise UserError(f"{label} chase_weight = {weight:g}: give a weight from 0 to 1")
        flight, alert = _flight_distances(item, label)
        out.append(GroupSpec(name=name, species=species, fish=fish, schedule=tuple(schedule), seed=seed,
                             start_position=None if start is None else tuple(float(v) for v in start),
                             flee=flags["flee"], radius=_number(item, "radius", 0.5, label), flight_distance=flight,
                             alert_distance=alert, chase=flags["chase"], chase_target=target, chase_weight=weight,
                             chase_speed=_number(item, "chase_speed", None, label, low=1e-6)))
    return out


# -- the artist's set (usd_set.py) -----------------------------------------------------------------


def _set_file(spec, label: str, base: Path) -> Path:
    from .usd_set import split_spec

    return split_spec(spec, base, f"{label} usd")[0]


def _predator_keys_from_set(item: dict, label: str, base: Path) -> np.ndarray:
    """[[predator]] usd = "set.usda:/World/shark": rows (t, x, y, z) of the animated prim's origin."""
    from .usd_set import read_set_motion

    if "keys" in item:
        raise UserError(f"{label}: give keys or usd, not both")
    times, matrices = read_set_motion(item["usd"], base, f"{label} usd")
    return np.column_stack([times, matrices[:, :3, 3]])


def _set_obstacles(table: dict, where: str, base: Path) -> list:
    """[obstacles] usd = "set.usda" (every Mesh of the set) and prims = [...] (only those under these prims)."""
    from .usd_set import read_set_meshes, split_spec

    if not table:
        return []
    label = f"{where} [obstacles]"
    _known(table, SET_OBSTACLE_FIELDS, label)
    if not isinstance(table.get("usd"), str):
        raise UserError(f"{label} has no usd; add usd = \"set.usda\" (an artist's set: its meshes are obstacles)")
    path, prim = split_spec(table["usd"], base, f"{label} usd")
    if prim is not None:
        raise UserError(f"{label} usd = {table['usd']!r}: name the file only, and the prims in prims = [...] "
                        "(or one prim in [[obstacle]] usd)")
    prims = table.get("prims", [])
    if not (isinstance(prims, list) and all(isinstance(p, str) for p in prims)):
        raise UserError(f"{label} prims = {prims!r}: give prim paths, e.g. prims = [\"/World/rocks\"]")
    field = f"{label} usd" if not prims else f"{label} prims"
    read_set_meshes(str(path), None, field, prims=prims or None)  # every bad input fails here, named
    return [SetObstacleSpec(path, prims=tuple(prims), field=field)]


def _sets_used(paths, predators, obstacles) -> tuple:
    """Every set file the shot reads, once, in the order met (the export references them)."""
    files = [o.path for o in obstacles if isinstance(o, SetObstacleSpec)]
    files += [p.source for p in (*paths, *predators) if p.source is not None]
    return tuple(dict.fromkeys(files))


def _path_from_set(item: dict, label: str, base: Path):
    """[path] usd = "set.usda:/World/path": (points [n, 3] in simulation metres, closed, the set file)."""
    from .usd_set import read_set_curve

    if "points" in item:
        raise UserError(f"{label}: give points or usd, not both")
    points, closed = read_set_curve(item["usd"], base, f"{label} usd")
    return points, closed, _set_file(item["usd"], label, base)


def _obstacles(items, where: str, base: Path) -> list:
    out = []
    for label, item in _tables(items, where, "obstacle", OBSTACLE_FIELDS):
        kinds = [k for k in ("mesh", "usd", "floor") if k in item]
        if len(kinds) != 1:
            raise UserError(f"{label}: give one of mesh = \"rock.obj\" (a closed .obj, .stl, .ply or .glb), "
                            "usd = \"set.usda:/World/rock\" or floor = -8 (a floor plane, m)"
                            + (f", not {' and '.join(kinds)}" if kinds else ""))
        if kinds == ["floor"]:
            out.append(_floor(item, label))
        elif kinds == ["usd"]:
            out.append(_set_obstacle(item, label, base))
        else:
            out.append(_mesh_obstacle(item, label, base))
    return out


def _only(item: dict, allowed, label: str, what: str) -> None:
    extra = [k for k in item if k not in allowed]
    if extra:
        raise UserError(f"{label}: {extra[0]} does not apply to {what}; drop it")


def _mesh_obstacle(item: dict, label: str, base: Path) -> ObstacleSpec:
    _only(item, ("mesh", "position", "scale", "yaw_deg", "keys", "loop"), label, "a mesh file")
    if not isinstance(item["mesh"], str):
        raise UserError(f"{label} mesh = {item['mesh']!r}: give a file name such as \"rock.obj\"")
    mesh = (base / item["mesh"]).resolve()
    if not mesh.is_file():
        raise UserError(f"{label} mesh {mesh} does not exist; check the path (relative to the shot file)")
    position = item.get("position", [0.0, 0.0, 0.0])
    if _rows([position], 3) is None:
        raise UserError(f"{label} position = {position!r}: give [x, y, z] in metres")
    scale = _number(item, "scale", 1.0, label, low=1e-9)
    yaw = item.get("yaw_deg", 0.0)
    if not isinstance(yaw, (int, float)) or isinstance(yaw, bool) or not np.isfinite(yaw):
        raise UserError(f"{label} yaw_deg = {yaw!r}: give a number of degrees")
    keys, loop = _obstacle_keys(item, label)
    return ObstacleSpec(mesh, tuple(float(v) for v in position), scale, float(yaw), keys=keys, loop=loop)


def _obstacle_keys(item: dict, label: str) -> tuple[tuple, bool]:
    """[[obstacle]] keys = [[t, x, y, z, yaw_deg], ...] and loop: a mesh that moves."""
    loop = item.get("loop", False)
    if not isinstance(loop, bool):
        raise UserError(f"{label} loop = {loop!r}: give true or false")
    if "keys" not in item:
        if loop:
            raise UserError(f"{label} loop = true needs keys = [[t, x, y, z, yaw_deg], ...]")
        return (), False
    for key in ("position", "yaw_deg"):
        if key in item:
            raise UserError(f"{label}: {key} and keys both place the mesh; put it in the keys")
    arr = _rows(item["keys"], 5)
    if arr is None:
        raise UserError(f"{label} keys: give rows [time s, x, y, z m, yaw degrees], e.g. keys = "
                        "[[0, -8, -4, 0, 0], [10, 8, -4, 0, 90]]")
    if np.any(np.diff(arr[:, 0]) <= 0):
        raise UserError(f"{label} keys: the times must increase")
    return tuple(map(tuple, arr)), loop


def _set_obstacle(item: dict, label: str, base: Path) -> SetObstacleSpec:
    """[[obstacle]] usd = "set.usda:/World/rock": one prim of a set, placed (and animated) by the set."""
    from .usd_set import read_set_meshes, split_spec

    _only(item, ("usd",), label, "an obstacle from a set (the set places it)")
    field = f"{label} usd"
    path, prim = split_spec(item["usd"], base, field)
    if prim is None:
        raise UserError(f"{field} = {item['usd']!r}: name the prim, e.g. \"{path.name}:/World/rock\" "
                        "(every mesh of a set: [obstacles] usd)")
    read_set_meshes(item["usd"], base, field)  # every bad input fails here, named
    return SetObstacleSpec(path, prim=prim, field=field)


def _floor(item: dict, label: str) -> FloorSpec:
    """[[obstacle]] floor = y: a floor plane (seabed) at height y (m), sloping with normal = [x, y, z]."""
    _only(item, ("floor", "normal"), label, "a floor plane")
    height = item["floor"]
    if not isinstance(height, (int, float)) or isinstance(height, bool) or not np.isfinite(height):
        raise UserError(f"{label} floor = {height!r}: give the floor's height in metres, e.g. floor = -8")
    normal = item.get("normal", [0.0, 1.0, 0.0])
    if not (isinstance(normal, list) and len(normal) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in normal)) \
            or not np.all(np.isfinite(normal)) or normal[1] <= 0:
        raise UserError(f"{label} normal = {normal!r}: give [x, y, z] pointing up into the water (y > 0)")
    return FloorSpec(float(height), tuple(float(v) for v in normal))


def _food(items, where: str) -> list[FoodSpec]:
    out = []
    for label, item in _tables(items, where, "food", FOOD_FIELDS):
        for key in ("time", "position", "count"):
            if key not in item:
                raise UserError(f"{label} has no {key}; a drop is time = s, position = [x, y, z] m, count = pellets")
        position = item["position"]
        if not (isinstance(position, list) and len(position) == 3 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in position)):
            raise UserError(f"{label} position = {position!r}: give [x, y, z] in metres")
        count = item["count"]
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise UserError(f"{label} count = {count!r}: give a whole number of pellets >= 1")
        out.append(FoodSpec(time=_number(item, "time", 0.0, label), position=tuple(float(v) for v in position),
                            count=count, spread=_number(item, "spread", 1.0, label),
                            sink_speed=_number(item, "sink_speed", FoodSpec.sink_speed, label),
                            bottom_seconds=_number(item, "bottom_seconds", FoodSpec.bottom_seconds, label)))
    return out


def _check_food(settings: ShotSettings, where: str) -> None:
    """The drops against the shot's volume and length (shot.check_food), each error naming its [[food]] table."""
    if not settings.food:
        return
    from .config import load_species
    from .shot import check_food

    check_food(settings, load_species(settings.species), label=lambda n: f"{where} [[food]] #{n}")

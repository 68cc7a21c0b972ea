"""The held-out entries of `cbil report`: recordings minutes long, each in its own scene, on its held-out split.

The table is ``cbil_taichi/scenes/held_out.toml``. Each entry is measured as `cbil compare` measures a scene
(report/compare_run.py's :func:`compare_scene`): the shipped priors ``<prior>.npz`` / ``<prior>_<method>.npz``
of each learned method, the rule controllers (Boids, the goal rules, the circling rule, the random walk: with
the entry's tuned parameters where it names them) and a school that does nothing, filmed in the scene, against
the pieces of the scene's held-out split of the recording; the ``real`` row is the leave-one-out floor (each
file against the others, a single file's halves). Rows carry the six distribution statistics' JS (the five of
the other entries and the distance to the nearest side wall), their mean with its 90 % interval, the latent JS
and Frechet distance under the report's MVAE, and in a ring the reversal rate and the one-way fraction.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from ..errors import UserError

RULE_ROWS = ("boids", "rules", "circling", "random", "zeros")
"""The rule rows of a held-out entry (compare's controller names; 'zeros' does nothing)."""
REAL_ROW = "real (leave-one-out)"


@dataclasses.dataclass(frozen=True)
class HeldOutSpec:
    """One entry of held_out.toml (see the module notes)."""

    name: str
    behaviour: str
    scene: str
    folder: str
    prior: str
    split: str = "test"
    rules: dict = dataclasses.field(default_factory=dict)
    task: str = "none"
    """Every held-out entry's priors are trained with no task: the recording is the behaviour."""
    direction: str | None = None

    def __post_init__(self):
        from ..controllers.registry import rule_params
        from ..video.track_reference import SPLITS

        where = f"held_out.toml [{self.name}]"
        if self.split not in SPLITS:
            raise UserError(f"{where}: split '{self.split}' must be one of {', '.join(SPLITS)}")
        for rule, params in self.rules.items():
            if rule not in RULE_ROWS[:-1] or not isinstance(params, dict):
                raise UserError(f"{where}.rules: '{rule}' must be one of {', '.join(RULE_ROWS[:-1])} with a table "
                                "of parameters")
            rule_params("random_walk" if rule == "random" else rule, params)

    def files(self, scene, data: Path) -> list[Path]:
        """The recording's files that the scene's split names, in the data folder."""
        from ..video.track_reference import parse_block

        names = dict.fromkeys(parse_block(entry)[0] for entry in getattr(scene, self.split))
        if not names:
            raise UserError(f"held_out.toml [{self.name}]: scene '{scene.name}' names no {self.split} split")
        return [Path(data) / self.folder / n for n in names]


def load_held_out(text: str | None = None) -> dict[str, HeldOutSpec]:
    """The entries of held_out.toml (or of ``text``), in file order."""
    from .references import load_table

    data = load_table("held_out.toml", text)
    fields = {f.name for f in dataclasses.fields(HeldOutSpec)} - {"name", "task", "direction"}
    out = {}
    for name, row in data.items():
        unknown = sorted(set(row) - fields) if isinstance(row, dict) else []
        if not isinstance(row, dict) or unknown:
            raise UserError(f"held_out.toml [{name}]: " + (f"unknown field(s) {', '.join(unknown)}" if unknown
                                                            else "must be a table"))
        try:
            out[name] = HeldOutSpec(name=name, **row)
        except TypeError as exc:
            raise UserError(f"held_out.toml [{name}]: {exc}") from None
    return out


def reference_pieces(paths, scene, split: str | None):
    """The pieces of ``paths`` in ``scene`` that `cbil compare` uses: in a ring at least 10 s long (shorter
    ones say little about direction changes), elsewhere at least 1 s."""
    from ..video.track_reference import load_track_reference

    fps = float(scene.fps) if scene.fps else 30.0
    min_frames = int(math.ceil((10.0 if scene.cage.shape == "ring" else 1.0) * fps))
    return load_track_reference(paths, scene, splits=None if split is None else (split,), min_frames=min_frames)


def held_out_rows(spec: HeldOutSpec, data: Path | None, priors: Path, mvae, settings, bar=None) -> tuple[list, dict]:
    """The report's rows of one held-out entry and a summary of its reference (UserError when the data
    folder or a file is missing)."""
    from ..learn.prior import load_prior
    from ..video.scene import load_scene
    from .compare_run import compare_scene
    from .run import LEARNED, find_prior

    if data is None:
        from .references import DATA_ENV

        raise UserError(f"no folder of reference recordings (pass --data DIR or set {DATA_ENV})")
    scene = load_scene(spec.scene)
    paths = spec.files(scene, data)
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise UserError(f"{missing[0]} not found")
    pieces = reference_pieces(paths, scene, spec.split)
    if settings.held_out_reference_s is not None:  # a quick run: the first seconds of every piece
        pieces = [dataclasses.replace(p, tracks=p.tracks.slice(0, min(p.tracks.num_frames, int(
            settings.held_out_reference_s * p.tracks.fps)))) for p in pieces]
    priors_by_method, paths_by_method = {}, {}
    for method in LEARNED:
        path = find_prior(priors, spec.prior, method)
        if path is not None:
            priors_by_method[method], paths_by_method[method] = load_prior(path), path
    variants = {rule: (rule, dict(params)) for rule, params in spec.rules.items()}
    names = [r for r in RULE_ROWS if r not in variants]
    table = compare_scene(scene, pieces, names, priors_by_method, fish=scene.fish, seconds=settings.held_out_seconds,
                          schools=settings.held_out_schools, seed=settings.seed, bootstrap=settings.held_out_bootstrap,
                          mvaes=(mvae,), variants=variants, bar=bar)
    by_name = {row["controller"]: row for row in table}
    rows = []
    for method in LEARNED + RULE_ROWS + (REAL_ROW,):
        base = {"entry": spec.name, "task": "none", "direction": "", "scene": spec.scene,
                "method": "real" if method == REAL_ROW else method, "prior": "", "status": "ok"}
        if method in LEARNED and method not in priors_by_method:
            rows.append({**base, "status": "not trained", "prior": f"{spec.prior}_{method}.npz"})
            continue
        if method in LEARNED:
            base["prior"] = paths_by_method[method].name
            base["training_steps"] = int(priors_by_method[method].metadata.get("steps", 0))
        if method in variants:
            base["prior"] = "tuned: " + ", ".join(f"{k}={v}" for k, v in sorted(variants[method][1].items()))
        rows.append({**base, **_figures(by_name[method])})
    minutes = sum(p.tracks.num_frames / p.tracks.fps for p in pieces) / 60.0
    summary = {"scene": spec.scene, "split": spec.split, "files": [p.name for p in paths], "pieces": len(pieces),
               "minutes": round(minutes, 2), "behaviour": spec.behaviour}
    return rows, summary


def _figures(row: dict) -> dict:
    """A compare row as report columns (values; the mean of six with its interval)."""
    from .run import STATS

    out = {f"js_{k}": row[k][0] for k in STATS + ("wall_distance",)}
    out["js_mean5"] = sum(row[k][0] for k in STATS) / len(STATS)
    out["js_mean6"], out["js_mean6_low"], out["js_mean6_high"] = row["mean"]
    if "latent_0" in row:
        out["latent_js"] = row["latent_0"]["latent_js"][0]
        out["frechet"] = row["latent_0"]["frechet"][0]
    if "ring" in row:
        out["reversal_rate"] = row["ring"]["reversal_rate"]
        out["one_way_fraction"] = row["ring"]["one_way_fraction"]
    return {k: float(v) for k, v in out.items()}

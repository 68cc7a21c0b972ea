"""The one weights format of everything learned here: motion priors, PPO training checkpoints, the MVAE.

Every artefact is a pair of files::

    <name>.npz   the arrays (``np.savez``), read back with ``allow_pickle=False``: no pickle anywhere
    <name>.json  ``format`` and ``format_version`` (what wrote it), ``npz_sha256`` (the hash of the .npz,
                 so a torn pair, a truncated file or a file from another save is caught on load), and the
                 writer's own fields (a prior's sizes and command, an MVAE's config, a checkpoint's state tree)

Both are written atomically, the .npz first and the .json last, so a crash in between leaves a pair whose
hash does not match. Training state (a learner's model, optimiser, counters and RNG states: nested dicts,
lists and tuples of tensors, arrays and JSON scalars) is stored by :func:`write_state`: every tensor and array
in the .npz under its path in the tree (``optimizer/state/0/exp_avg``), the tree's skeleton in the .json's
``state``; a numpy Generator's state is its JSON-able ``bit_generator.state`` (:func:`generator_state`). :func:`read_weights` checks everything this layer knows (presence, JSON, format,
version, hash, a readable archive) and raises one-line :class:`~cbil_taichi.errors.UserError` s that name
the file and end with the caller's fix; the callers check their own contents (keys, shapes, finiteness).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_path
from .errors import UserError

HASH_FIELD = "npz_sha256"


def weight_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """``x``, ``x.npz`` or ``x.json`` -> (``x.npz``, ``x.json``)."""
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".npz", ".json") else path
    return stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")


def write_weights(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict[str, Any], *,
                  format: str, version: int, allow_nan: bool = False) -> tuple[Path, Path]:
    """Write ``arrays`` to ``<path>.npz`` and ``meta`` with ``format``, ``format_version`` and the hash to
    ``<path>.json``, each atomically; the metadata is serialised first, so bad metadata writes nothing."""
    npz_path, json_path = weight_paths(path)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = buf.getvalue()
    own = {k: v for k, v in meta.items() if k not in ("format", "format_version", HASH_FIELD)}
    meta = {"format": format, "format_version": version, **own, HASH_FIELD: hashlib.sha256(data).hexdigest()}
    text = json.dumps(meta, indent=2, allow_nan=allow_nan) + "\n"
    npz_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(npz_path) as tmp:
        tmp.write_bytes(data)
    with atomic_path(json_path) as tmp:
        tmp.write_text(text)
    return npz_path, json_path


def read_meta(path: str | os.PathLike, *, format: str, version: int, what: str, fix: str) -> dict[str, Any]:
    """The checked ``.json`` of a pair (both files present, a JSON object of this ``format`` and
    ``version``), without reading the arrays; ``what`` names the artefact in errors ("motion prior")."""
    npz_path, json_path = weight_paths(path)
    for p in (npz_path, json_path):
        if not p.is_file():
            raise UserError(f"{what} file {p} not found; the .npz and its .json must sit together ({fix})")
    try:
        meta = json.loads(json_path.read_text())
        if not isinstance(meta, dict):
            raise ValueError("top level is not an object")
    except (ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{what} metadata {json_path} is not valid JSON ({str(exc).splitlines()[0]}); {fix}") \
            from None
    if meta.get("format") != format:
        raise UserError(f"{json_path} is not a {what} (format {meta.get('format')!r}); {fix}")
    if meta.get("format_version") != version:
        raise UserError(f"{what} {json_path} has format version {meta.get('format_version')!r}, "
                        f"this cbil-taichi reads version {version}; {fix}")
    return meta


def read_weights(path: str | os.PathLike, *, format: str, version: int, what: str,
                 fix: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, metadata) of a pair written by :func:`write_weights`; every problem is a one-line UserError."""
    npz_path, json_path = weight_paths(path)
    meta = read_meta(path, format=format, version=version, what=what, fix=fix)
    data = npz_path.read_bytes()
    if hashlib.sha256(data).hexdigest() != meta.get(HASH_FIELD):
        raise UserError(f"{what} weights {npz_path} do not match {json_path.name} "
                        f"(changed, truncated or from another save); {fix}")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as exc:  # BadZipFile, EOFError, ValueError (object arrays), OSError
        raise UserError(f"{what} weights {npz_path} cannot be read ({type(exc).__name__}); {fix}") from None
    return arrays, meta


# -- training state: nested trees of tensors, arrays and scalars ------------------------------------


def flatten_state(tree: Any, prefix: str, arrays: dict[str, np.ndarray]) -> Any:
    """The JSON skeleton of ``tree``, each tensor or array moved into ``arrays`` under its path key."""
    import torch

    if isinstance(tree, torch.Tensor):
        arrays[prefix] = tree.detach().cpu().numpy()
        return {"__array__": prefix, "torch": True}
    if isinstance(tree, np.ndarray):
        arrays[prefix] = tree
        return {"__array__": prefix, "torch": False}
    if isinstance(tree, dict):
        if tree and all(isinstance(k, int) for k in tree):  # an optimiser's state is keyed by int
            return {"__intdict__": [[k, flatten_state(v, f"{prefix}/{k}", arrays)] for k, v in tree.items()]}
        if not all(isinstance(k, str) for k in tree):
            raise TypeError(f"cannot store dict keys at {prefix!r}: {list(tree)}")
        return {k: flatten_state(v, f"{prefix}/{k}", arrays) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        items = [flatten_state(v, f"{prefix}/{i}", arrays) for i, v in enumerate(tree)]
        return {"__tuple__": items} if isinstance(tree, tuple) else items
    if tree is None or isinstance(tree, (bool, int, float, str)):
        return tree
    if isinstance(tree, (np.integer, np.floating, np.bool_)):
        return tree.item()
    raise TypeError(f"cannot store {type(tree).__name__} at {prefix!r} in a state file")


def unflatten_state(skeleton: Any, arrays) -> Any:
    """The tree :func:`flatten_state` took apart (tensors come back as tensors, arrays as arrays)."""
    import torch

    if isinstance(skeleton, dict):
        if "__array__" in skeleton:
            arr = arrays[skeleton["__array__"]]
            return torch.from_numpy(np.array(arr)) if skeleton["torch"] else np.array(arr)
        if "__tuple__" in skeleton:
            return tuple(unflatten_state(v, arrays) for v in skeleton["__tuple__"])
        if "__intdict__" in skeleton:
            return {int(k): unflatten_state(v, arrays) for k, v in skeleton["__intdict__"]}
        return {k: unflatten_state(v, arrays) for k, v in skeleton.items()}
    if isinstance(skeleton, list):
        return [unflatten_state(v, arrays) for v in skeleton]
    return skeleton


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    """A numpy Generator's state as JSON-able data (its ``bit_generator.state``: names and integers)."""
    return dict(rng.bit_generator.state)


def set_generator_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    """Restore :func:`generator_state` into ``rng`` (ValueError when it is of another bit generator)."""
    rng.bit_generator.state = state


def write_state(path: str | os.PathLike, state: dict[str, Any], meta: dict[str, Any], *, format: str, version: int,
                allow_nan: bool = False) -> tuple[Path, Path]:
    """Write the named state trees of ``state`` (say ``{"ppo": ppo.state_dict()}``) and ``meta`` as one pair
    (:func:`write_weights`): arrays under ``<name>/<path>``, the skeleton in the .json's ``state``."""
    arrays: dict[str, np.ndarray] = {}
    skeleton = {name: flatten_state(tree, name, arrays) for name, tree in state.items()}
    return write_weights(path, arrays, {**meta, "state": skeleton}, format=format, version=version,
                         allow_nan=allow_nan)


def read_state(path: str | os.PathLike, *, format: str, version: int, what: str,
               fix: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(state trees, metadata) of a pair written by :func:`write_state`; a pair without a state tree (written
    by an older version) is a one-line UserError ending with ``fix``."""
    arrays, meta = read_weights(path, format=format, version=version, what=what, fix=fix)
    if not isinstance(meta.get("state"), dict):
        raise UserError(f"{weight_paths(path)[1]} holds no training state in this version's layout (written by an "
                        f"older cbil-taichi); {fix}")
    try:
        return {name: unflatten_state(tree, arrays) for name, tree in meta["state"].items()}, meta
    except (KeyError, TypeError) as exc:
        raise UserError(f"{what} {weight_paths(path)[0]} does not match its state tree ({exc}); {fix}") from None


__all__ = ["HASH_FIELD", "weight_paths", "write_weights", "read_meta", "read_weights", "flatten_state",
           "unflatten_state", "generator_state", "set_generator_state", "write_state", "read_state"]

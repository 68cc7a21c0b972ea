"""MVAE weights and training checkpoints in the project's weights format (``cbil_taichi/weights.py``):
arrays in ``<name>.npz`` (no pickles) plus a JSON sidecar ``<name>.json``.

* The ``.npz`` holds every tensor as a plain array (``np.savez``, loaded with ``allow_pickle=False``):
  ``model/<state_dict key>`` for the weights; a training checkpoint is the trainer's state trees
  (:func:`cbil_taichi.weights.write_state`: ``model``, ``optimizer``, the RNG states, the epoch's order), so
  its ``model/...`` arrays load as an MVAE too.
* The ``.json`` holds ``format``, ``format_version``, ``version`` (the package), ``kind``
  (``"mvae"`` or ``"mvae-train"``), ``config`` (an :class:`MVAEConfig` dict), ``npz_sha256``
  (the hash of the companion ``.npz``, so a torn pair or a truncated file is caught) and whatever
  metadata the caller adds (metrics, data sources, the command line, training step ...).

Loading validates the config, the set of keys and every shape, and rejects NaN or infinite weights;
every problem is a one-line :class:`UserError`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import __version__
from ..errors import UserError
from ..weights import read_weights, unflatten_state, weight_paths, write_state, write_weights
from .model import MaskedVideoAutoEncoder, MVAEConfig

CHECKPOINT_FORMAT = "cbil-mvae"
CHECKPOINT_FORMAT_VERSION = 1


def _jsonable(value: Any) -> Any:
    """Turn numpy scalars and arrays, Paths and tuples into JSON types; NaN becomes None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def write_pair(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``arrays`` and ``meta`` (+ the package version) as ``<path>.npz`` / ``<path>.json``, atomically."""
    return write_weights(path, arrays, {**_jsonable(meta), "version": __version__}, format=CHECKPOINT_FORMAT,
                         version=CHECKPOINT_FORMAT_VERSION)


def read_pair(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a pair written by :func:`write_pair`; any damage is a UserError naming the file."""
    npz_path, _ = weight_paths(path)
    arrays, meta = read_weights(path, format=CHECKPOINT_FORMAT, version=CHECKPOINT_FORMAT_VERSION,
                                what="MVAE checkpoint", fix="train one with `cbil train-mvae` or restore both files")
    for key, arr in arrays.items():
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            raise UserError(f"{npz_path}: array {key} contains NaN or infinite values; the run diverged, "
                            "retrain with a lower --lr")
    return arrays, meta


def write_training_state(path: str | os.PathLike, state: dict[str, Any], meta: dict[str, Any]) -> tuple[Path, Path]:
    """A training checkpoint: the state trees ``state`` (``model`` among them) and ``meta``, as one pair."""
    return write_state(path, state, {**_jsonable(meta), "version": __version__}, format=CHECKPOINT_FORMAT,
                       version=CHECKPOINT_FORMAT_VERSION)


def read_training_state(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """(state trees, metadata) of :func:`write_training_state`; damage, or a checkpoint of an older layout, is a
    one-line UserError."""
    arrays, meta = read_pair(path)
    if not isinstance(meta.get("state"), dict):
        raise UserError(f"{weight_paths(path)[1]} is a checkpoint of an older cbil-taichi; start the run again "
                        f"without --resume (delete the checkpoint pair first)")
    return {name: unflatten_state(tree, arrays) for name, tree in meta["state"].items()}, meta


def model_arrays(model: MaskedVideoAutoEncoder) -> dict[str, np.ndarray]:
    return {f"model/{k}": v.detach().cpu().numpy() for k, v in model.state_dict().items()}


def load_state(model: MaskedVideoAutoEncoder, arrays: dict[str, np.ndarray], where: Path) -> None:
    """Copy ``model/...`` arrays into ``model``, checking keys and shapes."""
    state = model.state_dict()
    stored = {k[len("model/"):]: v for k, v in arrays.items() if k.startswith("model/")}
    missing, extra = sorted(set(state) - set(stored)), sorted(set(stored) - set(state))
    if missing or extra:
        raise UserError(f"{where}: weights do not fit the MVAE config (missing {missing[:3]}, "
                        f"unexpected {extra[:3]}); retrain")
    for k, v in stored.items():
        if tuple(v.shape) != tuple(state[k].shape):
            raise UserError(f"{where}: weight {k} has shape {tuple(v.shape)}, the config needs "
                            f"{tuple(state[k].shape)}; retrain")
    model.load_state_dict({k: torch.from_numpy(np.array(v, dtype=np.float32)) for k, v in stored.items()})


def save_mvae(path: str | os.PathLike, model: MaskedVideoAutoEncoder, **meta: Any) -> tuple[Path, Path]:
    """Write the model's weights and config (plus ``meta``: metrics, data, command ...)."""
    return write_pair(path, model_arrays(model), {**meta, "kind": "mvae", "config": model.config.to_dict()})


def read_config(meta: dict[str, Any], where: Path) -> MVAEConfig:
    try:
        return MVAEConfig.from_dict(meta.get("config"))
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from exc


def load_mvae(path: str | os.PathLike, expect: MVAEConfig | None = None) -> tuple[MaskedVideoAutoEncoder, dict]:
    """Load a model written by :func:`save_mvae` (or a training checkpoint); returns (model in eval mode, meta).

    ``expect``: if given, the stored config must equal it (a UserError otherwise).
    """
    arrays, meta = read_pair(path)
    npz_path, json_path = weight_paths(path)
    config = read_config(meta, json_path)
    if expect is not None and config != expect:
        diff = {k: (v, getattr(expect, k)) for k, v in config.to_dict().items() if getattr(expect, k) != v}
        raise UserError(f"{json_path}: MVAE config differs from the expected one {diff} (stored, expected)")
    model = MaskedVideoAutoEncoder(config)
    load_state(model, arrays, npz_path)
    model.eval()
    return model, meta


def default_mvae_path() -> Path:
    """The shipped MVAE (cbil_taichi/priors/mvae.npz)."""
    from importlib import resources

    return Path(str(resources.files("cbil_taichi.priors").joinpath("mvae.npz")))


def load_frozen_mvae(path: str | os.PathLike | None):
    """The MVAE at ``path`` (None: the shipped one) in eval mode with no gradients, and its path; UserError for a
    missing or broken file."""
    path = Path(path) if path is not None else default_mvae_path()
    if not path.is_file():
        raise UserError(f"--mvae {path} does not exist; pass a model written by `cbil train-mvae`")
    model, _ = load_mvae(path)
    for p in model.parameters():
        p.requires_grad_(False)
    return model, path

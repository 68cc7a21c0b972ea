"""The shipped motion prior: a trained actor as plain float32 arrays plus a JSON description.

Files (``export_prior``; both written atomically, the JSON last)::

    <name>.npz   allow_pickle=False, float32:
                 actor.<i>.weight [out, in], actor.<i>.bias [out]   i = 0 .. len(hidden)
                 log_std [act_dim]       (kept for reference; the prior acts deterministically)
                 obs_mean [obs_dim], obs_var [obs_dim]
    <name>.json  format, format_version, task, species, obs_layout, obs_layout_version, obs_dim,
                 act_dim, hidden, activation, normalization {kind, eps, clip}, action,
                 training_command, steps, final_task_return, created (UTC ISO 8601),
                 npz_sha256, plus any other metadata keys given

A residual prior (metadata ``residual_on`` = {"controller": "rules" | "boids", "params": {...}})
adds its output to that rule controller's action in the same state before the clip: ``act`` then
takes the base actions (``LearnedController`` and ``evaluation.prior_policy`` compute them).

Acting (``Prior.act``) is deterministic: ``z = clip((obs - mean) / sqrt(var + eps), -clip, clip)``,
hidden layers ``h = act(W h + b)``, output ``clip(W h + b, -1, 1)`` -- the Gaussian mean clipped the
way training clips applied actions (``networks.clip_action``), no tanh squashing.

Backend: torch (inference_mode, addmm on pre-transposed [in, out] weights, in-place activations)
was faster than numpy in every measured run (``benchmarks/bench_policy.py``; figures in
docs/benchmarks.md), so ``Prior.act`` uses it; ``Prior.act_numpy`` is kept as the reference
implementation (equal to within 2e-5, see tests/test_prior.py).
``act`` runs blocks of at most ``ACT_CHUNK`` rows through all layers into preallocated buffers
(the activations stay in the core's cache, nothing is allocated per call); the blocks give the
same bits as one batch (tests/test_prior.py checks it against the plain layer-by-layer pass).

Precision: ``act(obs, precision="bfloat16")`` runs the matrix products and their biases in
bfloat16 (normalisation, tanh and clipping stay in float32), which CPUs with AMX or AVX512-BF16 execute several
times faster than float32; actions then differ by about 1e-2. ``precision="auto"`` (what the
learned controller uses) picks bfloat16 only for large batches on such a CPU (``precision.py``);
on other CPUs it keeps float32 but, from ``FAST_MIN_BATCH`` agents, computes tanh as
2 sigmoid(2x) - 1 (torch's tanh costs as much as the matrix products on AVX2; the sigmoid a
quarter of it) with the affine parts folded into the weights (``_sigmoid_layers``): actions
then differ from "float32" by about 1e-7 (``mode`` says which arithmetic a call uses).
``precision="float32"`` is the bit-stable reference.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import UserError
from ..weights import read_meta, read_weights, write_weights
from .networks import ACTIVATIONS, ActorCritic
from .normalize import RunningMeanStd
from ..precision import resolve

PRIOR_FORMAT = "cbil-motion-prior"
PRIOR_FORMAT_VERSION = 1
REQUIRED_METADATA = ("task", "species", "obs_layout", "obs_layout_version")
_DERIVED = ("format", "format_version", "obs_dim", "act_dim", "hidden", "activation", "normalization",
            "action", "created", "npz_sha256")


def _paths(path: str | Path) -> tuple[Path, Path]:
    path = Path(path)
    if path.suffix == ".json":
        path = path.with_suffix(".npz")
    if path.suffix != ".npz":
        raise UserError(f"motion prior path {path} must end in .npz (its .json sits beside it)")
    return path, path.with_suffix(".json")


def export_prior(path_npz: str | Path, ppo_or_actor, normaliser: RunningMeanStd | None,
                 metadata: dict[str, Any]) -> Path:
    """Write ``<name>.npz`` and ``<name>.json`` for a trained ``PPO`` or ``ActorCritic``.

    ``normaliser``: the observation ``RunningMeanStd`` the policy was trained with; None takes
    the PPO's own when it normalises observations, else stores the identity (mean 0, var 1).
    ``metadata`` must hold task, species, obs_layout (name), obs_layout_version (int); may hold
    training_command, steps, final_task_return and further JSON-serialisable keys.
    """
    npz_path, json_path = _paths(path_npz)
    model: ActorCritic = getattr(ppo_or_actor, "model", ppo_or_actor)
    if not isinstance(model, ActorCritic):
        raise TypeError(f"export_prior needs a PPO or an ActorCritic, not {type(ppo_or_actor).__name__}")
    if normaliser is None and getattr(getattr(ppo_or_actor, "cfg", None), "normalize_obs", False):
        normaliser = ppo_or_actor.obs_rms
    missing = [k for k in REQUIRED_METADATA if k not in metadata]
    if missing:
        raise ValueError(f"prior metadata lacks {missing}")
    clash = [k for k in _DERIVED if k in metadata]
    if clash:
        raise ValueError(f"prior metadata must not set {clash}: export_prior derives them")

    arrays: dict[str, np.ndarray] = {}
    for i, layer in enumerate(model.actor_linears()):
        arrays[f"actor.{i}.weight"] = layer.weight.detach().cpu().numpy().astype(np.float32)
        arrays[f"actor.{i}.bias"] = layer.bias.detach().cpu().numpy().astype(np.float32)
    arrays["log_std"] = model.log_std.detach().cpu().numpy().astype(np.float32)
    if normaliser is not None:
        arrays["obs_mean"] = normaliser.mean.cpu().numpy().astype(np.float32)
        arrays["obs_var"] = normaliser.var.cpu().numpy().astype(np.float32)
        norm = {"kind": "running_mean_std", "eps": normaliser.eps, "clip": normaliser.clip}
    else:
        arrays["obs_mean"] = np.zeros(model.obs_dim, np.float32)
        arrays["obs_var"] = np.ones(model.obs_dim, np.float32)
        norm = {"kind": "none", "eps": 0.0, "clip": math.inf}
    bad = [k for k, a in arrays.items() if not np.isfinite(a).all()]
    if bad:
        raise ValueError(f"refusing to export a prior with non-finite values in {bad}")
    if arrays["obs_mean"].shape != (model.obs_dim,):
        raise ValueError(f"normaliser has shape {arrays['obs_mean'].shape}, the actor takes {model.obs_dim}")

    meta = {
        "task": metadata["task"],
        "species": metadata["species"],
        "obs_layout": metadata["obs_layout"],
        "obs_layout_version": int(metadata["obs_layout_version"]),
        "obs_dim": model.obs_dim,
        "act_dim": model.act_dim,
        "hidden": list(model.hidden),
        "activation": model.activation,
        "normalization": {**norm, "clip": None if math.isinf(norm["clip"]) else norm["clip"]},
        "action": "clip(base + mean, -1, 1)" if metadata.get("residual_on") else "clip(mean, -1, 1)",
        "training_command": metadata.get("training_command"),
        "steps": metadata.get("steps"),
        "final_task_return": metadata.get("final_task_return"),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    meta.update({k: v for k, v in metadata.items() if k not in meta})
    write_weights(npz_path, arrays, meta, format=PRIOR_FORMAT, version=PRIOR_FORMAT_VERSION)
    return npz_path


BF16_MIN_BATCH = 4096
"""Below this many agents a float32 forward pass is fast enough that bfloat16 gains little."""
ACT_CHUNK = 2048
"""Rows that pass through all layers together, so that their activations stay in the core's cache."""
MIN_ROWS_PER_THREAD = 512
"""Fewer rows than this per thread run on one thread (the hand-over would cost more than it saves)."""
THREADED_BELOW = 32
"""Batches this small keep torch's intra-op threads: MKL's sums for a few rows depend on them."""
FAST_OUTPUT_COLUMNS = 16
"""Width of the "fast" network's zero-padded output layer."""
FAST_MIN_BATCH = 4096
"""From this many agents "auto" on a CPU without fast bfloat16 computes tanh as 2 sigmoid(2x) - 1."""

_POOL: tuple[int, ThreadPoolExecutor] | None = None


def _pool(workers: int) -> ThreadPoolExecutor:
    """The process's helper threads for Prior.act (grown to ``workers``, never shrunk; a forked
    child, which has none of its parent's threads, gets its own)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid() or _POOL[1]._max_workers < workers:
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=max(workers, 1), thread_name_prefix="cbil-prior"))
    return _POOL[1]


class Prior:
    """A loaded motion prior (use ``load_prior``): deterministic actions for a batch of agents."""

    def __init__(self, path: Path, metadata: dict[str, Any], weights: list[np.ndarray],
                 biases: list[np.ndarray], log_std: np.ndarray, obs_mean: np.ndarray,
                 obs_var: np.ndarray) -> None:
        self.path = path
        self.metadata = metadata
        self.obs_dim = int(metadata["obs_dim"])
        self.act_dim = int(metadata["act_dim"])
        self.activation = metadata["activation"]
        norm = metadata["normalization"]
        self.obs_clip = math.inf if norm.get("clip") is None else float(norm["clip"])
        self.log_std = log_std
        self.obs_mean = obs_mean
        self.obs_var = obs_var
        if norm["kind"] == "none":
            inv_std = np.ones_like(obs_var, dtype=np.float64)
        else:
            inv_std = 1.0 / np.sqrt(obs_var.astype(np.float64) + float(norm["eps"]))
        self._inv_std = inv_std.astype(np.float32)
        self._weights_t = [np.ascontiguousarray(w.T) for w in weights]  # [in, out] for x @ W
        self._biases = biases
        self._torch = [(torch.from_numpy(w), torch.from_numpy(b)) for w, b in zip(self._weights_t, biases)]
        self._torch_mean = torch.from_numpy(obs_mean)
        self._torch_inv_std = torch.from_numpy(self._inv_std)
        self._bf16 = [(w.to(torch.bfloat16), b.to(torch.bfloat16)) for w, b in self._torch]
        self._fast = self._sigmoid_layers(weights, biases)
        self._work: list[list[torch.Tensor]] = []  # per thread: layer outputs for ACT_CHUNK rows
        self.residual_on: dict | None = metadata.get("residual_on") or None
        """{"controller", "params"} of the rule controller a residual prior corrects, else None."""

    @staticmethod
    def _sigmoid_layers(weights, biases) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The "fast" network: tanh(z) = 2 sigmoid(2z) - 1, with the 2z and the 2s - 1 folded into
        the weights (a hidden layer after another sees s: W tanh + b = 2 W s + b - W 1), so that a
        hidden layer is an addmm and an in-place sigmoid; the output layer padded with zero columns
        to FAST_OUTPUT_COLUMNS (MKL's GEMM is about 3x faster with 16 columns than with 3)."""
        layers = []
        for i, (w, b) in enumerate(zip(weights, biases)):
            w, b = w.T.astype(np.float64), b.astype(np.float64)  # [in, out]
            if i > 0:
                w, b = 2.0 * w, b - w.sum(axis=0)
            if i < len(weights) - 1:
                w, b = 2.0 * w, 2.0 * b
            else:
                cols = max(FAST_OUTPUT_COLUMNS, w.shape[1])
                w = np.pad(w, ((0, 0), (0, cols - w.shape[1])))
                b = np.pad(b, (0, cols - b.shape[0]))
            layers.append((torch.from_numpy(np.ascontiguousarray(w, np.float32)),
                           torch.from_numpy(b.astype(np.float32))))
        return layers

    def actor_arrays(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The actor's layers as (weight [out, in], bias [out]) float32 copies, input to output."""
        return [(np.ascontiguousarray(w.T), b.copy()) for w, b in zip(self._weights_t, self._biases)]

    def _check_obs(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"prior {self.path.name} takes obs [M, {self.obs_dim}], got {obs.shape}")
        return obs

    def _check(self, obs: np.ndarray, base: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        obs = self._check_obs(obs)
        if (self.residual_on is None) != (base is None):
            raise ValueError(f"prior {self.path.name} is residual on {self.residual_on['controller']}: pass its "
                             "base actions" if self.residual_on else
                             f"prior {self.path.name} is not residual: it takes no base actions")
        if base is not None:
            base = np.asarray(base, dtype=np.float32)
            if base.shape != (obs.shape[0], self.act_dim):
                raise ValueError(f"base actions must be [{obs.shape[0]}, {self.act_dim}], got {base.shape}")
        return obs, base

    def act(self, obs: np.ndarray, precision: str = "float32", base: np.ndarray | None = None,
            out: np.ndarray | None = None) -> np.ndarray:
        """Deterministic actions float32 [M, act_dim] in [-1, 1] for obs float32 [M, obs_dim].

        ``precision``: "float32", "bfloat16" (matrix products only), "auto" or "fast" (see module
        doc and ``mode``). ``base`` [M, act_dim]: the base controller's actions, for a residual prior only.
        ``out``: a C-contiguous float32 [M, act_dim] array to write the actions into (returned);
        a new array when None. Not thread-safe: a Prior keeps one workspace."""
        obs, base = self._check(obs, base)
        return self._run(obs, precision, base, out, clip=True)

    def output(self, obs: np.ndarray, precision: str = "float32", out: np.ndarray | None = None) -> np.ndarray:
        """The actor's unclipped output float32 [M, act_dim] (a residual prior's correction):
        ``act`` is ``clip(base + output, -1, 1)``, bit for bit. ``precision`` and ``out`` as in ``act``."""
        return self._run(self._check_obs(obs), precision, None, out, clip=False)

    def mode(self, precision: str, rows: int) -> str:
        """The arithmetic ``act`` uses for a batch of ``rows``: "float32" (torch's tanh, bit-stable),
        "bfloat16" or "fast" (float32 with tanh from torch's sigmoid: what "auto" picks for large
        batches without fast bfloat16; ``act`` also takes "fast" itself, for tanh priors)."""
        tanh = self.activation == "tanh"
        if precision == "fast":
            return "fast" if tanh else "float32"
        mode = resolve(precision, rows, BF16_MIN_BATCH)
        if precision == "auto" and mode == "float32" and rows >= FAST_MIN_BATCH and tanh:
            return "fast"
        return mode

    def _run(self, obs, precision, base, out, clip: bool) -> np.ndarray:
        m = obs.shape[0]
        if out is None:
            out = np.empty((m, self.act_dim), np.float32)
        elif out.shape != (m, self.act_dim) or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise ValueError(f"out must be C-contiguous float32 [{m}, {self.act_dim}], got {out.dtype} {out.shape}")
        mode = self.mode(precision, m)
        x, y = torch.from_numpy(obs), torch.from_numpy(out)
        b = None if base is None else torch.from_numpy(base)
        threads = torch.get_num_threads()
        parts = max(1, min(threads, m // MIN_ROWS_PER_THREAD))
        bounds = [m * k // parts for k in range(parts + 1)]
        while len(self._work) < parts:
            self._work.append([])
        if m < THREADED_BELOW:  # torch's own threads, as before (MKL's bits depend on them here)
            self._rows(0, x, y, b, 0, m, mode, clip)
            return out
        # One torch thread per slice of rows instead of torch's threads on every op: no barrier per
        # op (on a busy machine each one waits for a descheduled thread) and no OpenMP thread left
        # spinning into the next Taichi kernel; from THREADED_BELOW rows the bits are the same.
        from ..runtime import torch_threads

        with torch_threads(1):
            jobs = [_pool(parts - 1).submit(self._rows, k, x, y, b, bounds[k], bounds[k + 1], mode, clip, True)
                    for k in range(1, parts)]
            self._rows(0, x, y, b, bounds[0], bounds[1], mode, clip)
            for job in jobs:
                job.result()
        return out

    def _rows(self, slot, x, y, b, lo, hi, mode, clip, helper: bool = False) -> None:
        """Rows lo .. hi - 1 in equal blocks of ACT_CHUNK / 2 to ACT_CHUNK rows (no small remainder,
        whose GEMM could take another kernel and give other bits); ``helper``: on a pool thread."""
        if helper:
            torch.set_num_threads(1)  # this thread's own OpenMP and MKL settings
        m = hi - lo
        step = -(-m // -(-m // ACT_CHUNK)) if m else 1
        with torch.inference_mode():
            for s in range(lo, hi, step):
                e = min(hi, s + step)
                h = self._forward(x[s:e], mode, slot)
                if b is None:
                    y[s:e].copy_(h)
                else:
                    torch.add(h, b[s:e], out=y[s:e])
                if clip:
                    y[s:e].clamp_(-1.0, 1.0)

    def _forward(self, x: torch.Tensor, mode: str, slot: int = 0) -> torch.Tensor:
        """The actor's unclipped output [rows, act_dim] for <= ACT_CHUNK rows of obs, in workspace
        ``slot`` (one per thread; valid until its next use). Row blocks give the same bits as one batch."""
        rows = x.shape[0]
        work = self._work[slot]
        if not work or work[0].shape[0] < rows:
            cap = min(max(rows, 1), ACT_CHUNK)
            work[:] = [torch.empty(cap, self.obs_dim)] + [torch.empty(cap, w.shape[1]) for w, _ in self._torch] \
                + [torch.empty(cap, self._fast[-1][0].shape[1])]  # the fast output layer's
        z = work[0][:rows]
        torch.sub(x, self._torch_mean, out=z)
        z.mul_(self._torch_inv_std).clamp_(-self.obs_clip, self.obs_clip)
        h = z
        layers = {"float32": self._torch, "bfloat16": self._bf16, "fast": self._fast}[mode]
        last = len(layers) - 1
        for i, (w, b) in enumerate(layers):
            dst = work[i + 2 if mode == "fast" and i == last else i + 1][:rows]
            if mode == "bfloat16":  # bf16 GEMM with its bias; the activation in float32
                dst.copy_(torch.addmm(b, h.to(torch.bfloat16), w))
            else:
                torch.addmm(b, h, w, out=dst)  # w is [in, out], contiguous: the fastest GEMM layout here
            if i < last:
                if mode == "fast":
                    dst.sigmoid_()
                elif self.activation == "tanh":
                    dst.tanh_()
                else:
                    torch.nn.functional.elu_(dst)
            h = dst
        return h[:, :self.act_dim]

    def act_numpy(self, obs: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """The same as ``act`` in plain numpy (reference implementation; slower, see module doc)."""
        obs, base = self._check(obs, base)
        h = (obs - self.obs_mean) * self._inv_std
        np.clip(h, -self.obs_clip, self.obs_clip, out=h)
        last = len(self._weights_t) - 1
        for i, (w, b) in enumerate(zip(self._weights_t, self._biases)):
            h = h @ w
            h += b
            if i < last:
                if self.activation == "tanh":
                    np.tanh(h, out=h)
                else:
                    h = np.where(h > 0, h, np.expm1(np.minimum(h, 0)))
        if base is not None:
            h += base
        return np.clip(h, -1.0, 1.0, out=h)

    @property
    def obs_version(self) -> int:
        """The observation layout version this prior was trained on."""
        return int(self.metadata["obs_layout_version"])

    def check_compatible(self, layout_name: str, layout_version, species: str | None = None) -> None:
        """UserError unless this prior was trained on that observation layout (``layout_version``: one
        version, or a tuple of the versions the caller can build) and species."""
        m = self.metadata
        versions = tuple(layout_version) if isinstance(layout_version, (tuple, list)) else (int(layout_version),)
        if m["obs_layout"] != layout_name or int(m["obs_layout_version"]) not in versions:
            built = " or ".join(f"v{v}" for v in versions)
            raise UserError(
                f"motion prior {self.path} was trained on observation layout "
                f"{m['obs_layout']!r} v{m['obs_layout_version']}, this run builds {layout_name!r} "
                f"{built}; retrain the prior (or start from --init-controller / --residual-on) or pick one "
                f"made for this layout")
        if species is not None and m["species"] != species:
            raise UserError(f"motion prior {self.path} was trained for species {m['species']!r}, "
                            f"not {species!r}; pass a prior trained for {species!r}")


def load_prior(path: str | Path) -> Prior:
    """Load and validate a prior written by ``export_prior``; every problem is a one-line UserError."""
    npz_path, json_path = _paths(path)
    fix = "re-export it with export_prior (cbil train) or pass another prior"
    meta = read_meta(npz_path, format=PRIOR_FORMAT, version=PRIOR_FORMAT_VERSION, what="motion prior", fix=fix)
    required = ("obs_dim", "act_dim", "hidden", "activation", "normalization", "npz_sha256",
                *REQUIRED_METADATA)
    missing = [k for k in required if k not in meta]
    if missing:
        raise UserError(f"motion prior metadata {json_path} lacks {missing}; {fix}")
    try:
        obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
        hidden = [int(h) for h in meta["hidden"]]
        norm = meta["normalization"]
        if norm["kind"] not in ("running_mean_std", "none"):
            raise ValueError(f"normalization kind {norm['kind']!r}")
        float(norm["eps"])
    except (TypeError, ValueError, KeyError) as exc:
        raise UserError(f"motion prior metadata {json_path} has a bad field ({exc}); {fix}") from None
    residual = meta.get("residual_on")
    if residual is not None:
        from ..controllers.registry import rule_params

        if not isinstance(residual, dict) or not isinstance(residual.get("params"), dict):
            raise UserError(f"motion prior metadata {json_path}: residual_on must be an object with "
                            f"controller and params; {fix}")
        try:
            rule_params(residual.get("controller"), residual["params"])
        except UserError as exc:
            raise UserError(f"motion prior metadata {json_path}: residual_on: {exc}; {fix}") from None
    if meta["activation"] not in ACTIVATIONS:
        raise UserError(f"motion prior {json_path} uses activation {meta['activation']!r}, "
                        f"expected one of {sorted(ACTIVATIONS)}; {fix}")
    arrays, _ = read_weights(npz_path, format=PRIOR_FORMAT, version=PRIOR_FORMAT_VERSION, what="motion prior",
                             fix=fix)

    sizes = [obs_dim, *hidden, act_dim]
    expected = {}
    for i in range(len(sizes) - 1):
        expected[f"actor.{i}.weight"] = (sizes[i + 1], sizes[i])
        expected[f"actor.{i}.bias"] = (sizes[i + 1],)
    expected.update(log_std=(act_dim,), obs_mean=(obs_dim,), obs_var=(obs_dim,))
    for key, shape in expected.items():
        if key not in arrays:
            raise UserError(f"motion prior weights {npz_path} lack array {key!r}; {fix}")
        a = arrays[key]
        if a.shape != shape or a.dtype != np.float32:
            raise UserError(f"motion prior weights {npz_path}: {key} is {a.dtype}{list(a.shape)}, "
                            f"expected float32{list(shape)} for the sizes in {json_path.name}; {fix}")
        if not np.isfinite(a).all():
            raise UserError(f"motion prior weights {npz_path}: {key} holds NaN or inf; "
                            f"the training diverged -- {fix}")
    if (arrays["obs_var"] < 0).any():
        raise UserError(f"motion prior weights {npz_path}: obs_var is negative; {fix}")
    n = len(sizes) - 1
    return Prior(npz_path, meta,
                 [arrays[f"actor.{i}.weight"] for i in range(n)],
                 [arrays[f"actor.{i}.bias"] for i in range(n)],
                 arrays["log_std"], arrays["obs_mean"], arrays["obs_var"])


def shipped_prior_path(stem: str) -> Path | None:
    """cbil_taichi/priors/<stem>.npz when the package ships it, else None."""
    from importlib import resources

    path = Path(str(resources.files("cbil_taichi.priors").joinpath(f"{stem}.npz")))
    return path if path.is_file() else None

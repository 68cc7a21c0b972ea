"""Taichi start-up for entry points and tests (never at import time)."""

from __future__ import annotations

import contextlib
import io
import os

_initialised = False


def init_taichi(arch: str = "cpu", threads: int | None = None, debug: bool = False) -> None:
    """Initialise Taichi once per process: CPU by default, quiet, offline kernel cache on."""
    global _initialised
    if _initialised:
        return
    import taichi as ti

    archs = {"cpu": ti.cpu, "gpu": ti.gpu, "cuda": ti.cuda, "vulkan": ti.vulkan}
    kwargs = dict(arch=archs[arch], default_fp=ti.f32, default_ip=ti.i32, offline_cache=True,
                  log_level=ti.ERROR, debug=debug, random_seed=0)
    if threads is None and "CBIL_THREADS" in os.environ:
        threads = int(os.environ["CBIL_THREADS"])
    if threads:
        kwargs["cpu_max_num_threads"] = threads
    if os.environ.get("CBIL_FAST_COMPILE") == "1":
        # Taichi's opt_level 0 instead of 1: every new School's kernels compile in about 60 % of the
        # time, and the school step ran as fast (docs/benchmarks.md); the test suite sets it
        kwargs["opt_level"] = 0
    with contextlib.redirect_stdout(io.StringIO()):  # ti.init prints "Starting on arch=..."
        ti.init(**kwargs)
    _initialised = True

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
        _memoise_source_positions()
    with contextlib.redirect_stdout(io.StringIO()):  # ti.init prints "Starting on arch=..."
        ti.init(**kwargs)
    _initialised = True


def _memoise_source_positions() -> None:
    """Have Taichi's front end format each kernel line's source position once per process.

    Taichi formats a position message (file, line, the source with a caret line, text-wrapped) for every
    statement and expression each time it turns a kernel into IR, and every new School or controller
    instance is a new kernel instantiation: about a fifth of the quick report's run went there
    (docs/benchmarks.md). The message depends only on where the node is in which function's source, so
    the same key gives the same text. A private Taichi method: left alone if this Taichi has none.
    """
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:  # pragma: no cover - another Taichi layout
        return
    original = getattr(ASTTransformerContext, "get_pos_info", None)
    if original is None or getattr(original, "_cbil_memoised", False):
        return
    cache: dict = {}

    def get_pos_info(self, node):
        key = (self.file, self.lineno_offset, self.indent, getattr(getattr(self.func, "func", None), "__name__", ""),
               type(node).__name__, getattr(node, "lineno", None), getattr(node, "end_lineno", None),
               getattr(node, "col_offset", None), getattr(node, "end_col_offset", None))
        text = cache.get(key)
        if text is None:
            text = cache[key] = original(self, node)
        return text

    get_pos_info._cbil_memoised = True
    ASTTransformerContext.get_pos_info = get_pos_info


@contextlib.contextmanager
def torch_threads(n: int):
    """torch's intra-op thread count set to ``n`` inside the block and restored after it, also on an error
    (the count is process-wide: a change that leaks slows or changes every later torch call)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)

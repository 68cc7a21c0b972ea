"""runtime.init_taichi's fast-compile mode (set for the suite by conftest.py): the memoised source
positions must leave Taichi's compile errors pointing at the right line of the right kernel."""

import inspect

import pytest


def _line_of(func, text: str) -> int:
    lines, start = inspect.getsourcelines(func)
    return start + next(i for i, line in enumerate(lines) if text in line)


def test_fast_compile_memoises_positions_and_errors_still_name_their_line():
    import taichi as ti
    from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext

    from cbil_taichi.runtime import init_taichi

    init_taichi()
    assert getattr(ASTTransformerContext.get_pos_info, "_cbil_memoised", False)

    @ti.kernel
    def first() -> ti.i32:
        a = 1
        return a + not_defined_first  # noqa: F821

    @ti.kernel
    def second() -> ti.i32:
        b = 2
        c = b * 3
        return c + not_defined_second  # noqa: F821

    for kernel, name in ((first, "not_defined_first"), (second, "not_defined_second")):
        for _ in range(2):  # the second compile attempt reads the memoised positions
            with pytest.raises(Exception) as err:
                kernel()
            message = str(err.value)
            assert name in message
            assert f"line {_line_of(kernel, name)}," in message, message

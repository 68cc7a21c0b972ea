"""The import arrows run one way: config -> sim -> controllers -> env -> learn -> commands.

Checked on the source (every ``import``, module-level or inside a function), so a lazy import
that would climb a layer is caught as well as a top-level one.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = [
    {"(package)", "errors", "precision", "progress", "runtime", "priors", "scenes", "species", "detectors"},
    {"atomic", "metrics", "cli_support"},
    {"cache", "rundir", "weights"},
    {"rigs"},
    {"config"},
    {"sim", "exporters"},
    {"controllers", "render"},
    {"env", "animate", "video", "behaviour", "usd_set"},
    {"mvae", "detect"},
    {"learn"},
    {"groups"},
    {"shot"},
    {"shotfile"},
    {"report", "synth"},
    {"commands"},
    {"sweep"},
    {"cli"},
    {"blender_addon"},
]
"""Lowest first: a module may import its own package and the layers below its own."""
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}
SOURCE_DIRS = {"cbil_taichi": ROOT / "cbil_taichi", "rigs": ROOT / "rigs", "exporters": ROOT / "exporters"}
NUMPY_ONLY = ("rigs", "exporters")
"""Usable from a DCC's own Python: no taichi, no torch."""


def _modules():
    """(file, its dotted name under cbil_taichi) for every source file."""
    for top, folder in SOURCE_DIRS.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            prefix = ["cbil_taichi"] if top == "cbil_taichi" else ["cbil_taichi", top]
            yield path, prefix + parts


def _imports(path: Path, parts: list[str]):
    """Absolute names of everything ``path`` imports."""
    package = parts[:-1]  # a module's package; for __init__, the package itself
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                yield ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.module or ""


def _part(name: list[str]) -> str:
    """The layer name of a cbil_taichi module: its subpackage or top-level module."""
    return name[1] if len(name) > 1 and name[1] != "__init__" else "(package)"


def test_every_package_has_a_layer():
    parts = {_part(name) for _, name in _modules()}
    assert parts <= set(RANK), f"give these a layer in LAYERS: {sorted(parts - set(RANK))}"


@pytest.mark.parametrize("path,name", [pytest.param(p, n, id=str(p.relative_to(ROOT))) for p, n in _modules()])
def test_imports_only_reach_down(path, name):
    mine = _part(name)
    for target in _imports(path, name):
        t = target.split(".")
        if t[0] != "cbil_taichi" or len(t) == 1:
            continue
        theirs = _part(t)
        if theirs == mine:
            continue
        assert RANK[theirs] < RANK[mine], (
            f"{path.relative_to(ROOT)} ({mine}, layer {RANK[mine]}) imports {target} "
            f"({theirs}, layer {RANK[theirs]}): imports must point to lower layers")


def test_controllers_and_sim_import_no_learning():
    for path, name in _modules():
        if _part(name) in ("controllers", "sim"):
            for target in _imports(path, name):
                assert not target.startswith(("cbil_taichi.learn", "cbil_taichi.mvae")), \
                    f"{path.relative_to(ROOT)} imports {target}"


def test_rigs_and_exporters_need_neither_taichi_nor_torch():
    for path, name in _modules():
        if _part(name) in NUMPY_ONLY:
            for target in _imports(path, name):
                assert target.split(".")[0] not in ("taichi", "torch"), f"{path.relative_to(ROOT)} imports {target}"


def test_the_checker_sees_a_climbing_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from ..learn.ppo import PPO\n")
    assert list(_imports(bad, ["cbil_taichi", "sim", "bad"])) == ["cbil_taichi.learn.ppo"]


def _private_imports(path: Path, name: list[str]):
    """(module, name) for every ``from <other part> import _private`` in ``path``."""
    package = name[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            target = (".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
                      if node.level else node.module or "")
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    yield target, alias.name


def test_no_private_names_cross_a_package():
    for path, name in _modules():
        for target, private in _private_imports(path, name):
            t = target.split(".")
            if t[0] == "cbil_taichi":
                assert _part(t) == _part(name), (
                    f"{path.relative_to(ROOT)} imports the private {private} from {target}: make it public there")


def test_every_package_is_installed():
    """pyproject.toml lists packages by hand: a new subpackage must be added there, or a wheel lacks it."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"cbil_taichi"} | {"cbil_taichi." + ".".join(p.parent.relative_to(ROOT / "cbil_taichi").parts)
                               for p in (ROOT / "cbil_taichi").rglob("__init__.py") if p.parent != ROOT / "cbil_taichi"}
    found |= {"cbil_taichi.rigs", "cbil_taichi.exporters"}
    assert found <= listed, f"add to [tool.setuptools] packages in pyproject.toml: {sorted(found - listed)}"

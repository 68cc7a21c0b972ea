"""`cbil blender-addon --out cbil_taichi_blender.zip`: the Blender add-on, packed as an extension."""

import zipfile
from importlib import resources

from ..cli_support import prepare_output

HELP = "write the Blender add-on (an extension .zip for Blender 4.2 and later: Edit > Preferences > Get Extensions > Install from Disk)"
PACKAGE = "cbil_taichi_blender"
"""The add-on's folder in the zip and its extension id."""


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, help="the .zip to write")


def addon_files() -> dict[str, bytes]:
    """The zip's members: the add-on's ``__init__.py`` and its ``blender_manifest.toml`` (this version's)."""
    from .. import __version__

    source = resources.files("cbil_taichi.blender_addon")
    manifest = source.joinpath("blender_manifest.toml").read_text().replace("{version}", __version__)
    return {f"{PACKAGE}/__init__.py": source.joinpath("addon.py").read_bytes(),
            f"{PACKAGE}/blender_manifest.toml": manifest.encode()}


def run(args) -> int:
    from ..atomic import atomic_path

    out = prepare_output(args.out, (".zip",), "--out")
    with atomic_path(out) as tmp:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in addon_files().items():
                info = zipfile.ZipInfo(name, date_time=(2024, 1, 1, 0, 0, 0))  # same bytes every time
                info.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(info, data)
    print(f"wrote {out.resolve()}: install it in Blender with Edit > Preferences > Get Extensions > Install from Disk")
    return 0

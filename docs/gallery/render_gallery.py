"""Regenerate the README gallery in docs/gallery/: one frame of each fish gallery example (the shot's
``--preview``), a frame of each gallery shot file and a line-up of the built-in fish species' rigs, side and
top views, mid tail beat.

    python docs/gallery/render_gallery.py [--skip-shots]

The shots run with the examples' defaults (shark_circle: 30 sharks, angelfish_alignment: 50,
sardine_aggregation: 500 on the learned prior; 10 s each) and write their USD to a temporary folder. The shot
files (examples/shots/feeding_frenzy.toml) are drawn at the frame SHOT_FILES names, where the pellets are in the
water, by the same preview painter.
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SHOTS = ("shark_circle", "angelfish_alignment", "sardine_aggregation")
SHOT_FILES = {"feeding_frenzy": 11.0, "reef_pass": 11.0}
"""Shot files of examples/shots/ and the time (s) of the frame drawn: the feeding frenzy after its third drop, the
reef pass as the shark crosses the stream."""
PREVIEW_WIDTH = 720
"""The previews are 960 x 480; scaled to this width they stay a few tens of kB."""


def render_shots() -> list[Path]:
    """Run each example with --preview; keep the PNG (downscaled), drop the USD."""
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in SHOTS:
            png = Path(tmp) / f"{name}.png"
            subprocess.run([sys.executable, str(ROOT / "examples" / f"{name}.py"), "--out", str(Path(tmp) / f"{name}.usdc"),
                            "--preview", str(png)], check=True)
            written.append(_shrink(png, HERE / f"{name}.png"))
    return written


def render_shot_files() -> list[Path]:
    """Each shot file of SHOT_FILES simulated (nothing written but the picture) and drawn at its frame."""
    import dataclasses

    from cbil_taichi.config import load_species
    from cbil_taichi.exporters.preview import write_preview_png
    from cbil_taichi.shot import preview_scenery, shot_cage, simulate_shot
    from cbil_taichi.shotfile import load_shot_file

    written = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, at in SHOT_FILES.items():
            settings = load_shot_file(ROOT / "examples" / "shots" / f"{name}.toml", Path(tmp) / f"{name}.npz")
            cache, _ = simulate_shot(settings)
            k = min(int(round(at * cache.fps)), cache.num_frames - 1) + 1
            cut = dataclasses.replace(cache, positions=cache.positions[:k], orientations=cache.orientations[:k],
                                      speeds=cache.speeds[:k], turn_rates=cache.turn_rates[:k],
                                      extra_points={key: v[:k] for key, v in cache.extra_points.items()})
            species = load_species(settings.species)
            cage = shot_cage(settings, species)
            png = Path(tmp) / f"{name}.png"
            write_preview_png(png, cut, cage.half_extents, cage.shape == "cylinder",
                              bottom_y=cage.bounds_y(species.kind)[0], scenery=preview_scenery(settings))
            written.append(_shrink(png, HERE / f"{name}.png"))
    return written


def _shrink(png: Path, out: Path) -> Path:
    """``png`` scaled to PREVIEW_WIDTH and written to ``out``."""
    img = cv2.imread(str(png))
    h, w = img.shape[:2]
    img = cv2.resize(img, (PREVIEW_WIDTH, round(h * PREVIEW_WIDTH / w)), interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(out), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return out


def _srgb(linear) -> np.ndarray:
    return np.clip(np.asarray(linear, np.float64), 0.0, 1.0) ** (1.0 / 2.2)


def _draw(points: np.ndarray, faces: np.ndarray, color, v: int, depth: int, size: tuple[int, int],
          scale: float) -> np.ndarray:
    """Body x to the left (head left), axis ``v`` up, faces painted far to near along ``depth`` with a
    Lambert term on their normals; ``color``: one linear RGB, or one per vertex [V, 3] (the exported
    vertex colours: countershading, stripes)."""
    h, w = size
    img = np.full((h, w, 3), 250, np.uint8)
    y0 = h / 2 + 8  # below the label
    tri = points[faces].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    light = np.zeros(3)
    light[depth], light[v] = 0.8, 0.6
    shade = 0.45 + 0.55 * np.abs(n @ light)
    order = np.argsort(tri[:, :, depth].mean(1))
    color = np.asarray(color, np.float64)
    face_color = color[faces].mean(axis=1) if color.ndim == 2 else np.broadcast_to(color, (len(faces), 3))
    base = _srgb(face_color)[:, ::-1] * 255  # BGR
    px = np.stack([w / 2 - tri[..., 0] * scale, y0 - tri[..., v] * scale], -1)
    for i in order:
        c = tuple(int(x) for x in np.clip(base[i] * shade[i], 0, 255))
        cv2.fillConvexPoly(img, np.round(px[i] * 4).astype(np.int32), c, lineType=cv2.LINE_AA, shift=2)
    return img


def render_lineup() -> Path:
    """Every built-in fish species' rig at unit length, mid tail beat: side view and top view side by side."""
    from cbil_taichi.config import builtin_species, load_species
    from cbil_taichi.rigs.fish import FishRigParams, build_fish_rig
    from cbil_taichi.rigs.shading import rig_vertex_colors
    from cbil_taichi.rigs.skinning import linear_blend_skin
    from cbil_taichi.rigs.swim import segment_angles, yaw_quaternions

    rows = []
    for name in builtin_species():
        species = load_species(name)
        if species.kind != "fish":
            continue
        rig = build_fish_rig(FishRigParams(**species.rig), name=name)
        theta = segment_angles(rig, np.array(1.2), np.array(1.0), np.array(0.0), species.swim_params())
        posed = linear_blend_skin(rig, yaw_quaternions(np.diff(theta, axis=-1, prepend=np.float32(0.0))))
        extent = 2.0 * np.abs(posed[:, 1]).max() + 0.12  # room for the label above a deep fish
        scale = min(200.0, 150 / extent)
        colors = rig_vertex_colors(rig, np.asarray([species.color]))[0]  # as the shots export them
        side = _draw(posed, rig.faces, colors, 1, 2, (150, 230), scale)
        top = _draw(posed, rig.faces, colors, 2, 1, (150, 230), scale)
        row = np.concatenate([side, top], 1)
        label = f"{name}  {species.body_length:g} m  {species.min_speed:g}-{species.max_speed:g} m/s"
        cv2.putText(row, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (40, 40, 40), 1, cv2.LINE_AA)
        rows.append(row)
    grid = [np.concatenate(rows[i:i + 2] if i + 1 < len(rows) else [rows[i], np.full_like(rows[i], 250)], 1)
            for i in range(0, len(rows), 2)]
    out = HERE / "species.png"
    cv2.imwrite(str(out), np.concatenate(grid, 0), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-shots", action="store_true", help="only redraw the species line-up")
    args = parser.parse_args()
    written = [render_lineup()] + ([] if args.skip_shots else render_shots() + render_shot_files())
    for path in written:
        print(f"wrote {path} ({path.stat().st_size / 1000:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

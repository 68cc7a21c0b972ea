"""A dataset's card (card.json and card.md: what made it and what it holds) and its contact sheet (last frames
with the boxes drawn: yellow on normal fish, red on abnormal ones)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..atomic import atomic_path
from .spec import ABNORMAL_RGB, CATEGORIES, NORMAL_RGB

SHEET_CELLS = 16
SHEET_COLUMNS = 4
SHEET_CELL_WIDTH = 400


def write_card(folder: Path, card: dict) -> None:
    """card.json and card.md in ``folder``."""
    with atomic_path(folder / "card.json") as tmp:
        tmp.write_text(json.dumps(card, indent=1) + "\n")
    with atomic_path(folder / "card.md") as tmp:
        tmp.write_text(card_markdown(card))


def card_markdown(card: dict) -> str:
    """The card as a short Markdown page."""
    names = [c["name"] for c in CATEGORIES]
    lines = [f"# Synthetic dataset: {card['scene'] or card['species']}", "",
             f"Made by `{card['generator']}` with seed {card['seed']}:", "", f"    {card['command']}", "",
             f"- images: {card['image_size'][0]} x {card['image_size'][1]} px, "
             f"{'colour' if card['color'] else 'greyscale'}; clips of {card['frames']} frames "
             f"{card['frame_interval_s']:g} s apart",
             f"- world: {card['species']} ({card['fish']} fish a school), {card['controller']} controller, "
             f"task {card['task']}; camera: {card['camera']['model']}, {card['camera']['px_per_m']:.1f} px/m, "
             f"body length {card['body_length_px']:.1f} px",
             f"- abnormal fractions: {', '.join(f'{k} {v:g}' for k, v in card['abnormal'].items()) or 'none'}; "
             f"isolated fish moved {card['isolation_bl']:g} BL from their group's centre and held apart", "",
             "| split | clips | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for split, counts in card["class_counts"].items():
        lines.append(f"| {split} | {card['clips'][split]} | " + " | ".join(str(counts[n]) for n in names) + " |")
    lines += ["", "Randomisation per clip (uniform ranges): look " +
              ", ".join(f"{k} {v[0]:g}-{v[1]:g}" for k, v in card["look_ranges"].items()) + "; camera " +
              (", ".join(f"{k} {v[0]:g}-{v[1]:g}" for k, v in card["augment_ranges"].items())
               if card["augment"] else "effects off (--no-augment)") + ".", "",
              "Format: docs/synth.md (COCO annotations/<split>.json, YOLO labels/<split>/<clip>.txt).", ""]
    return "\n".join(lines)


def contact_sheet(frames: list[np.ndarray], annotations: list[list[dict]]) -> np.ndarray:
    """RGB uint8 grid of (up to SHEET_CELLS) last frames, each with its boxes (yellow normal, red abnormal)."""
    cells = []
    for frame, anns in zip(frames[:SHEET_CELLS], annotations[:SHEET_CELLS]):
        rgb = frame if frame.ndim == 3 else np.repeat(frame[..., None], 3, axis=2)
        scale = SHEET_CELL_WIDTH / rgb.shape[1]
        cell = cv2.resize(rgb, (SHEET_CELL_WIDTH, int(round(rgb.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        cell = np.ascontiguousarray(cell)
        for a in anns:
            x, y, w, h = (v * scale for v in a["bbox"])
            colour = NORMAL_RGB if a["category_id"] == 1 else ABNORMAL_RGB
            cv2.rectangle(cell, (int(round(x)), int(round(y))), (int(round(x + w)), int(round(y + h))), colour, 1)
        cells.append(cell)
    h, w = cells[0].shape[:2]
    columns = min(SHEET_COLUMNS, len(cells))
    rows = -(-len(cells) // columns)
    sheet = np.full((rows * (h + 2) + 2, columns * (w + 2) + 2, 3), 96, np.uint8)
    for i, cell in enumerate(cells):
        r, c = divmod(i, columns)
        sheet[2 + r * (h + 2):2 + r * (h + 2) + h, 2 + c * (w + 2):2 + c * (w + 2) + w] = cell
    return sheet


def write_contact_sheet(path: Path, frames: list[np.ndarray], annotations: list[list[dict]]) -> None:
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), contact_sheet(frames, annotations)[..., ::-1])

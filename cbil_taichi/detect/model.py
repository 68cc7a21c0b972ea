"""The detector: a small CenterNet-style network (Zhou et al. 2019, "Objects as Points") in plain torch, and
its file in the project's weights format.

Input: a clip of K greyscale frames stacked as channels, oldest first, at the model's scale (a fish is
``input_body_length_px`` long), each clip normalised by :func:`normalise` (minus the last frame's median,
over ``NORMALISE_SCALE``), so the tank's brightness does not matter. The backbone goes down to stride 32 (the
context that tells an isolated fish from one in its school: 4 body lengths span ~120 px at the default
scale) and comes back up, feature-pyramid style, to stride 4, where three heads predict:

* ``heat`` [C, H/4, W/4]: logits of a centre heatmap per class (focal loss, targets in ``targets.py``);
* ``size`` [2, H/4, W/4]: log(box width / L), log(box height / L), L = ``input_body_length_px``;
* ``offset`` [2, H/4, W/4]: the centre's sub-cell position in [0, 1).

Trained from scratch: no pretrained weights can be downloaded here, and none are needed for dark fish on a
plain tank.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..errors import UserError
from ..weights import read_weights, weight_paths, write_weights

FORMAT = "cbil-detector"
VERSION = 1
STRIDE = 4
PAD_TO = 32  # inputs are padded to a multiple of the backbone's deepest stride
NORMALISE_SCALE = 0.25
HEAT_PRIOR = 0.01  # initial heatmap probability (RetinaNet's bias initialisation)


@dataclasses.dataclass(frozen=True)
class DetectorConfig:
    """What the network is and the scale it works at (all stored in the detector's .json)."""

    classes: tuple[str, ...] = ("normal",)
    frames: int = 5
    width: int = 16
    input_body_length_px: float = 24.0
    """A fish's length in the network's input; frames are resized so that footage's fish are this long."""

    def __post_init__(self):
        if not self.classes or len(set(self.classes)) != len(self.classes):
            raise ValueError(f"classes must be distinct names, got {self.classes}")
        if self.frames < 1 or self.width < 4 or not self.input_body_length_px > 0:
            raise ValueError(f"bad detector config {self}")

    def to_dict(self) -> dict[str, Any]:
        return {"classes": list(self.classes), "frames": self.frames, "width": self.width,
                "input_body_length_px": self.input_body_length_px}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "DetectorConfig":
        return cls(classes=tuple(d["classes"]), frames=int(d["frames"]), width=int(d["width"]),
                   input_body_length_px=float(d["input_body_length_px"]))


def _conv(cin: int, cout: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class _Residual(nn.Module):
    def __init__(self, ch: int, dilation: int = 1):
        super().__init__()
        self.a = _conv(ch, ch, dilation=dilation)
        self.b = nn.Sequential(nn.Conv2d(ch, ch, 3, padding=dilation, dilation=dilation, bias=False),
                               nn.BatchNorm2d(ch))

    def forward(self, x):
        return F.relu(x + self.b(self.a(x)))


class CenterNet(nn.Module):
    """The network of the module notes; ``forward(x [B, K, H, W])`` -> dict of heat, size, offset at stride 4
    (H and W multiples of 32: see :func:`pad_input`)."""

    def __init__(self, config: DetectorConfig):
        super().__init__()
        self.config = config
        w, k = config.width, config.frames
        self.stem = _conv(k, w, 2)
        self.down4 = nn.Sequential(_conv(w, 2 * w, 2), _Residual(2 * w))
        self.down8 = nn.Sequential(_conv(2 * w, 3 * w, 2), _Residual(3 * w))
        self.down16 = nn.Sequential(_conv(3 * w, 4 * w, 2), _Residual(4 * w), _Residual(4 * w, dilation=2))
        self.down32 = nn.Sequential(_conv(4 * w, 4 * w, 2), _Residual(4 * w, dilation=2))
        n = 2 * w
        self.top = nn.Conv2d(4 * w, n, 1)
        self.lat16, self.lat8, self.lat4 = nn.Conv2d(4 * w, n, 1), nn.Conv2d(3 * w, n, 1), nn.Conv2d(2 * w, n, 1)
        self.smooth16, self.smooth8, self.smooth4 = _conv(n, n), _conv(n, n), _conv(n, n)
        self.heads = _conv(n, n)  # one trunk for the three 1x1 heads: stride 4 is where the time goes
        self.heat = nn.Conv2d(n, len(config.classes), 1)
        nn.init.constant_(self.heat.bias, -math.log((1 - HEAT_PRIOR) / HEAT_PRIOR))
        self.size, self.offset = nn.Conv2d(n, 2, 1), nn.Conv2d(n, 2, 1)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        c4 = self.down4(self.stem(x))
        c8 = self.down8(c4)
        c16 = self.down16(c8)
        c32 = self.down32(c16)
        p = self.smooth16(self.lat16(c16) + F.interpolate(self.top(c32), size=c16.shape[-2:], mode="nearest"))
        p = self.smooth8(self.lat8(c8) + F.interpolate(p, size=c8.shape[-2:], mode="nearest"))
        p = self.heads(self.smooth4(self.lat4(c4) + F.interpolate(p, size=c4.shape[-2:], mode="nearest")))
        return {"heat": self.heat(p), "size": self.size(p), "offset": self.offset(p)}


def normalise(clips: np.ndarray) -> np.ndarray:
    """float32 [B, K, H, W] network input of clips [B, K, H, W], uint8 or float in [0, 1] (module notes)."""
    clips = np.asarray(clips)
    x = clips.astype(np.float32) / 255.0 if clips.dtype == np.uint8 else clips.astype(np.float32)
    med = np.median(x[:, -1, ::4, ::4].reshape(len(x), -1), axis=1)
    return (x - med[:, None, None, None]) / NORMALISE_SCALE


def pad_input(x: torch.Tensor) -> torch.Tensor:
    """``x`` [B, K, H, W] padded at the bottom and right with zeros (the median level) to multiples of 32."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % PAD_TO, (-w) % PAD_TO
    return F.pad(x, (0, pw, 0, ph)) if ph or pw else x


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@dataclasses.dataclass
class Detector:
    """A trained detector: the network in eval mode, its config and its file's metadata."""

    model: CenterNet
    config: DetectorConfig
    meta: dict[str, Any]

    @property
    def train_body_length_px(self) -> float:
        """The body length in px of the footage it was trained on (its dataset's ``body_length_px``)."""
        return float(self.meta["train_body_length_px"])

    @property
    def frame_interval_s(self) -> float:
        return float(self.meta["frame_interval_s"])

    @property
    def score_threshold(self) -> float:
        return float(self.meta.get("score_threshold", 0.3))

    @property
    def category_ids(self) -> list[int]:
        """The COCO category id of each class (its dataset's; 1, 2, ... where the file does not say)."""
        ids = self.meta.get("category_ids")
        return [int(i) for i in ids] if ids else list(range(1, len(self.config.classes) + 1))


def save_detector(path: str | Path, model: CenterNet, meta: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``model`` (float32 weights, BatchNorm statistics included) and ``meta`` as a detector pair."""
    arrays = {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}
    return write_weights(path, arrays, {**meta, "config": model.config.to_dict(),
                                        "parameters": parameter_count(model)}, format=FORMAT, version=VERSION)


def load_detector(path: str | Path) -> Detector:
    """A detector pair written by :func:`save_detector` (one-line UserErrors for every problem)."""
    fix = "give a detector written by `cbil train-detector` (DIR/detector.npz) or a shipped one's name"
    arrays, meta = read_weights(path, format=FORMAT, version=VERSION, what="detector", fix=fix)
    try:
        config = DetectorConfig.from_dict(meta["config"])
        for key in ("train_body_length_px", "frame_interval_s"):
            float(meta[key])
        model = CenterNet(config)
        model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()})
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise UserError(f"detector {weight_paths(path)[0]} does not fit its metadata "
                        f"({str(exc).splitlines()[0][:120]}); {fix}") from None
    model.eval()
    return Detector(model, config, meta)


def shipped_detectors() -> list[str]:
    """Names of the detectors shipped in cbil_taichi/detectors/."""
    from importlib import resources

    folder = Path(str(resources.files("cbil_taichi.detectors")))
    return sorted(p.stem for p in folder.glob("*.npz") if p.with_suffix(".json").is_file())


def resolve_detector(text: str) -> Path:
    """A detector's path from a file name (with or without .npz) or a shipped detector's name."""
    from importlib import resources

    npz, _ = weight_paths(text)
    if npz.is_file() or Path(text).is_file():
        return npz
    if "/" not in text and text in shipped_detectors():
        return Path(str(resources.files("cbil_taichi.detectors").joinpath(f"{text}.npz")))
    names = ", ".join(shipped_detectors()) or "none shipped"
    raise UserError(f"detector {text} not found; give a detector file (DIR/detector.npz from `cbil train-detector`) "
                    f"or a shipped detector's name ({names})")

"""A fast per-cell student of the LW-Transformer: a small fully convolutional net over F_t.

The student maps the whole F_t to per-cell class logits in one pass: a convolution, then
dilated 3 × 3 convolutions (receptive field ``first_kernel + 2·Σ dilations`` cells, 19 by
default), then a 1 × 1 head. It is trained to reproduce the teacher's per-cell class
probabilities (``learning/distill.py``); it never sees a label.

Zero padding stands for the outside of the map. The input is scaled per channel by ``scale``
(1 / spread on the training maps) with no shift.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn


@dataclass
class StudentConfig:
    in_channels: int = 8  # C of F_t
    classes: int = 4  # K, the teacher's classes
    width: int = 24  # channels of every hidden layer: one core at 10 Hz on a 200 × 200 map
    first_kernel: int = 5  # cells, side of the first convolution
    dilations: tuple[int, ...] = field(default=(2, 4, 1))  # of the 3 × 3 layers after it

    def as_dict(self) -> dict:
        return asdict(self) | {"dilations": list(self.dilations)}

    @property
    def receptive_field(self) -> int:
        """Cells a side that one output cell sees."""
        return self.first_kernel + 2 * sum(self.dilations)


class CellStudent(nn.Module):
    """F_t ``(B, C, H, W)`` -> class logits ``(B, K, H, W)``, one prediction per cell."""

    def __init__(self, cfg: StudentConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.register_buffer("scale", torch.ones(cfg.in_channels))  # (C,) per-channel 1/spread
        k = cfg.first_kernel
        layers: list[nn.Module] = [nn.Conv2d(cfg.in_channels, cfg.width, k, padding=k // 2)]
        for d in cfg.dilations:
            layers += [nn.ReLU(), nn.Conv2d(cfg.width, cfg.width, 3, padding=d, dilation=d)]
        layers += [nn.ReLU(), nn.Conv2d(cfg.width, cfg.classes, 1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x * self.scale.view(1, -1, 1, 1)  # (B, C, H, W), zeros stay zeros
        return self.net(x)  # (B, K, H, W)

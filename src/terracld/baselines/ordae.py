"""The ORDAE-Net-style baseline (Gao et al. 2019): a BEV CNN trained on self-made labels.

Per-cell segmentation of a BEV grid by a fully convolutional network; positives from the vehicle's
path, negatives from automatically detected obstacles, the rest a *grey* region the loss ignores.

- Input: the feature map F_t (any channel layout), each channel standardised over the observed
  training cells.
- Heights relative to the local surface, the mean elevation over a square of
  ``SURFACE_WINDOW`` m around each cell (:func:`relative_heights`).
- Obstacle negatives: observed, not driven cells whose δz or height exceeds ``obstacle_height`` (m).
- Net: a dilated FCN (receptive field 31 cells), sigmoid output p(drivable), binary
  cross-entropy on positive and obstacle cells, the two sets balanced.
- Levels: p ≥ ``hi`` traversable, p ≤ ``lo`` non-traversable, in between (grey) risky;
  cells with no elevation get no level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.ndimage import uniform_filter
from torch import nn

from terracld.data.ontology import Level
from terracld.labels.windows import HEIGHT_CHANNELS
from terracld.mapping.cost import valid_cells

OBSTACLE_HEIGHT = 0.5  # m, the baseline's obstacle line: above a step a ground vehicle climbs
SURFACE_WINDOW = 4.0  # m, side of the square whose mean elevation the heights are taken from


class OrdaeNet(nn.Module):
    """A dilated FCN: ``(B, C, n, n)`` → logits of p(drivable) ``(B, n, n)``."""

    def __init__(self, in_channels: int, width: int = 32) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = in_channels
        for dilation in (1, 2, 4, 8):  # receptive field 31 cells ≈ 6 m at 0.2 m
            layers += [
                nn.Conv2d(c, width, 3, padding=dilation, dilation=dilation),
                nn.BatchNorm2d(width),
                nn.ReLU(inplace=True),
            ]
            c = width
        layers.append(nn.Conv2d(width, 1, 1))
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)[:, 0]


def local_surface(features: np.ndarray, channels: tuple[str, ...], window: int) -> np.ndarray:
    """The mean elevation ``(n, n)`` over the ``window`` × ``window`` cells around each cell: μ
    where predicted (Σ > 0), else μ̂ where observed; 0 with none in the window."""
    layer = dict(zip(channels, features, strict=True))
    observed = layer["observed"] > 0.5
    if "mu" in layer and "var" in layer:
        predicted = layer["var"] > 0
        height = np.where(predicted, layer["mu"], layer["mu_obs"])
        valid = predicted | observed
    else:  # a BEV input: the observed mean only
        height, valid = layer["mu_obs"], observed
    weight = uniform_filter(valid.astype(np.float64), window, mode="constant")
    total = uniform_filter(np.where(valid, height, 0.0).astype(np.float64), window, mode="constant")
    return np.where(weight > 1e-9, total / np.maximum(weight, 1e-9), 0.0)


def relative_heights(features: np.ndarray, channels: tuple[str, ...], window: int) -> np.ndarray:
    """``features`` with each height channel less :func:`local_surface` where it holds a value."""
    layer = dict(zip(channels, features, strict=True))
    surface = local_surface(features, channels, window)
    observed = layer["observed"] > 0.5
    out = features.copy()
    for c, name in enumerate(channels):
        if name not in HEIGHT_CHANNELS:
            continue
        holds = (layer["var"] > 0) if name == "mu" and "var" in layer else observed
        out[c] = np.where(holds, features[c] - surface, features[c])
    return out


def surface_window_cells(surface_window: float, cell_size: float) -> int:
    """The odd number of cells nearest to ``surface_window`` m (at least 3)."""
    return max(3, 2 * round(surface_window / cell_size / 2) + 1)


def obstacle_cells(
    features: np.ndarray, channels: tuple[str, ...], obstacle_height: float
) -> np.ndarray:
    """Automatically detected obstacles, ``(n, n)`` bool."""
    layer = dict(zip(channels, features, strict=True))
    observed = layer["observed"] > 0.5
    tall = layer["dz"] > obstacle_height
    if "mu_obs" in layer:
        tall |= layer["mu_obs"] > obstacle_height
    return observed & tall


@dataclass
class OrdaeModel:
    net: OrdaeNet
    mean: np.ndarray  # (C,) per-channel standardisation
    std: np.ndarray  # (C,)
    lo: float
    hi: float
    window: int  # cells of the local surface

    def inputs(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        """The map as the net sees it, before standardisation."""
        return relative_heights(features, channels, self.window)

    def probability(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        x = self.inputs(features, channels)
        x = (x - self.mean[:, None, None]) / self.std[:, None, None]
        self.net.eval()
        with torch.no_grad():
            logits = self.net(torch.from_numpy(x.astype(np.float32))[None])  # (1, n, n)
        return torch.sigmoid(logits)[0].numpy()

    def predict(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        """Level map ``(n, n)`` uint8 (``Level`` codes)."""
        p = self.probability(features, channels)
        level = np.full(p.shape, Level.RISKY, np.uint8)  # the grey region
        level[p >= self.hi] = Level.TRAVERSABLE
        level[p <= self.lo] = Level.NON_TRAVERSABLE
        level[~valid_cells(features, channels)] = Level.UNKNOWN
        return level


def _standardisation(maps: list[np.ndarray], channels: tuple[str, ...]) -> tuple[np.ndarray, ...]:
    obs = channels.index("observed")
    cells = np.concatenate([m[:, m[obs] > 0.5] for m in maps], axis=1)  # (C, N)
    mean, std = cells.mean(axis=1), cells.std(axis=1)
    mean[obs], std[obs] = 0.0, 1.0  # the mask stays 0 / 1
    return mean, np.where(std > 1e-6, std, 1.0)


@dataclass(frozen=True)
class OrdaeSettings:
    """The baseline's settings: its self-made labels, its net and training, its grey band."""

    window: int  # cells, side of the local surface (surface_window_cells of SURFACE_WINDOW)
    obstacle_height: float = OBSTACLE_HEIGHT  # m, δz or height of an obstacle negative
    epochs: int = 10  # passes over the key frames
    lr: float = 1e-3  # Adam's learning rate
    width: int = 32  # channels of the net's hidden layers
    lo: float = 0.3  # p(drivable) at or below which a cell is non-traversable
    hi: float = 0.7  # p(drivable) at or above which a cell is traversable
    seed: int = 0  # seed of the initial weights and of the order of the maps


def fit_ordae(
    maps: list[np.ndarray],
    positives: list[np.ndarray],
    channels: tuple[str, ...],
    settings: OrdaeSettings,
) -> OrdaeModel:
    """Train the net on the key frames' positive and obstacle cells (one map a step)."""
    window, obstacle_height, seed = settings.window, settings.obstacle_height, settings.seed
    epochs, lr, width = settings.epochs, settings.lr, settings.width
    torch.manual_seed(seed)
    maps = [relative_heights(m, channels, window) for m in maps]
    mean, std = _standardisation(maps, channels)
    x = torch.from_numpy(
        np.stack([(m - mean[:, None, None]) / std[:, None, None] for m in maps]).astype(np.float32)
    )  # (F, C, n, n)
    target = torch.from_numpy(np.stack(positives).astype(np.float32))  # (F, n, n)
    obstacles = np.stack(
        [
            obstacle_cells(m, channels, obstacle_height) & ~p
            for m, p in zip(maps, positives, strict=True)
        ]
    )
    pos_w = torch.from_numpy(np.stack(positives).astype(np.float32))
    neg_w = torch.from_numpy(obstacles.astype(np.float32))
    # Balance the two label sets so that the many obstacle cells do not swamp the path.
    weight = pos_w / pos_w.sum().clamp(min=1) + neg_w / neg_w.sum().clamp(min=1)  # (F, n, n)
    net = OrdaeNet(len(channels), width)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        net.train()
        for f in torch.randperm(len(maps), generator=gen):
            logits = net(x[f : f + 1])
            loss = nn.functional.binary_cross_entropy_with_logits(
                logits, target[f : f + 1], weight=weight[f : f + 1], reduction="sum"
            ) * len(maps)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return OrdaeModel(net, mean, std, settings.lo, settings.hi, window)

"""The supervised upper bound with our network: our encoder and classifier trained on ground truth.

The LW-Transformer behind the same token input and a classifier f_c with three outputs (the
levels), trained with cross-entropy on the ground-truth level of every token's centre cell of
the *training* frames, with the windows, augmentation, optimiser and schedule of
``learning.*``; one view a window, no key encoder, queue or prototypes. The level is
``argmax(log p + α · log(1 / prior))``, prior the training cells' level shares (α = 0: the plain
argmax). Prediction is the dense tiling of ``learning/predict.py``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, RandomSampler

from terracld.data.ontology import Level
from terracld.evaluation.metrics import N_LEVELS
from terracld.labels.dataset import WindowDataset, make_window_dataset
from terracld.labels.windows import centre_values
from terracld.learning.build import learner_args, make_learner
from terracld.learning.pico import LabelDisambiguation
from terracld.learning.predict import predict_probabilities
from terracld.learning.schedule import lr_at
from terracld.learning.step import align
from terracld.learning.trainer import sgd
from terracld.mapping.cost import valid_cells
from terracld.model.windows import patchify

if TYPE_CHECKING:
    from terracld.config import TerraConfig

log = logging.getLogger("terracld.baselines")


class LevelWindows(torch.utils.data.Dataset):
    """The windows of ``WindowDataset`` with each token's ground-truth level (255: none)."""

    def __init__(self, windows: WindowDataset, levels: Sequence[np.ndarray]) -> None:
        if len(levels) != len(windows.features):
            raise ValueError(f"{len(levels)} ground-truth maps for {len(windows.features)} frames")
        self.windows = windows
        self.levels = [np.asarray(g, np.int64) for g in levels]

    def set_epoch(self, epoch: int) -> None:
        self.windows.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> dict[str, Any]:
        item = self.windows[index]
        frame = int(item["frame"])
        level = centre_values(self.levels[frame], item["centres"].numpy(), fill=Level.UNKNOWN)
        item["level"] = torch.from_numpy(level)  # (W·W,) int64, original patch order
        return item


@dataclass
class SupervisedNet:
    core: LabelDisambiguation
    m: int
    w: int
    stride: int
    prior: np.ndarray  # (3,) the training cells' level shares
    alpha: float = 0.0  # level = argmax(log p + α · log(1 / prior))

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """``(n, n, 3)`` level probabilities of every cell of ``features: (C, n, n)``."""
        x = torch.from_numpy(np.asarray(features, np.float32))
        return predict_probabilities(self.core, x, self.m, self.w, self.stride).numpy()

    def levels(
        self, probs: np.ndarray, features: np.ndarray, channels: tuple[str, ...], alpha: float
    ) -> np.ndarray:
        """Level map ``(n, n)`` uint8 of ``probabilities``' output at ``alpha``; cells with no
        elevation get no level."""
        score = np.log(np.maximum(probs, 1e-12)) - alpha * np.log(np.maximum(self.prior, 1e-12))
        level = score.argmax(axis=-1).astype(np.uint8)
        level[~valid_cells(features, channels)] = Level.UNKNOWN
        return level

    def predict(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        return self.levels(self.probabilities(features), features, channels, self.alpha)


def fit_supervised_net(
    maps: list[np.ndarray],
    ground_truth: list[np.ndarray],
    channels: Sequence[str],
    cfg: TerraConfig,
) -> SupervisedNet:
    """Train on the key frames ``maps`` (each ``(C, n, n)``) and their level maps; ``cfg`` is a
    ``TerraConfig`` (its ``patch``, ``model`` and ``learning`` sections). Logs every tenth epoch."""
    from terracld.learning.training import fit_token_scale

    if not any((g != Level.UNKNOWN).any() for g in ground_truth):
        raise ValueError("no cell with a known ground truth to train the supervised network")
    lc = cfg.learning
    torch.manual_seed(lc.seed)
    args = learner_args(cfg, maps[0].shape[0], channels)
    args.update(k=N_LEVELS, queue=1)
    core = make_learner(**args)
    fit_token_scale(core, maps, cfg.patch.m)
    positives = [np.zeros(g.shape, bool) for g in ground_truth]  # unused: no candidate sets
    data = LevelWindows(make_window_dataset(maps, positives, channels, cfg), ground_truth)
    params = [p for p in core.parameters() if p.requires_grad]
    optimizer = sgd(params, lc.lr)
    core.train()
    t0 = time.monotonic()
    for epoch in range(lc.epochs):
        data.set_epoch(epoch)
        for group in optimizer.param_groups:
            group["lr"] = lr_at(epoch, lc.lr)
        gen = torch.Generator().manual_seed(lc.seed * 100_003 + epoch)
        loader = DataLoader(
            data, batch_size=lc.batch_size, sampler=RandomSampler(data, generator=gen)
        )
        for batch in loader:
            tokens = patchify(batch["views"][:, 0], cfg.patch.m)  # (B, T, C·M·M)
            _, logits = core(tokens)
            logits = align(logits, batch["token_index"][:, 0])  # (B, T, 3)
            level = batch["level"]  # (B, T)
            keep = batch["valid"] & (level != Level.UNKNOWN)
            if not bool(keep.any()):
                continue
            loss = F.cross_entropy(logits[keep], level[keep])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        if (epoch + 1) % 10 == 0 or epoch + 1 == lc.epochs:
            log.info(
                "supervised_net: epoch %d/%d, %.0f s", epoch + 1, lc.epochs, time.monotonic() - t0
            )
    core.eval()
    counts = np.zeros(N_LEVELS)
    for g in ground_truth:
        counts += np.bincount(g[g != Level.UNKNOWN].ravel(), minlength=N_LEVELS)[:N_LEVELS]
    prior = (counts + 1.0) / (counts.sum() + N_LEVELS)
    return SupervisedNet(core, cfg.patch.m, cfg.patch.w, cfg.patch.dense_stride, prior)

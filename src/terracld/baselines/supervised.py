"""The supervised upper bound: a classifier on the same features, trained on ground truth.

Each cell is described by its channels and their means over neighbourhoods of ``scales``
cells; a gradient-boosted tree ensemble (scikit-learn's ``HistGradientBoostingClassifier``)
learns the three levels from the ground truth of the *training* frames.

Channels named in ``drop`` are left out (``ABSOLUTE_HEIGHTS`` by default in an experiment: the
heights ``mu`` and ``mu_obs`` in the vehicle's frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter
from sklearn.ensemble import HistGradientBoostingClassifier

from terracld.data.ontology import Level
from terracld.mapping.cost import valid_cells

ABSOLUTE_HEIGHTS = ("mu", "mu_obs")  # channels of height in the vehicle's frame


def cell_descriptors(features: np.ndarray, scales: tuple[int, ...] = (5, 11)) -> np.ndarray:
    """Per-cell descriptors ``(n·n, C·(1 + len(scales)))`` of a map ``(C, n, n)``."""
    layers = [features]
    for size in scales:
        layers.append(uniform_filter(features, size=(1, size, size), mode="nearest"))
    stacked = np.concatenate(layers, axis=0)  # (C·(1 + S), n, n)
    return stacked.reshape(len(stacked), -1).T  # (n·n, C·(1 + S))


def kept_channels(channels: tuple[str, ...] | None, drop: tuple[str, ...]) -> list[int] | None:
    """Indices of ``channels`` not in ``drop`` (None: every channel)."""
    if not drop:
        return None
    if channels is None:
        raise ValueError("channels must be named to drop some")
    return [i for i, c in enumerate(channels) if c not in drop]


@dataclass
class SupervisedModel:
    classifier: HistGradientBoostingClassifier
    scales: tuple[int, ...]
    keep: list[int] | None = None  # the channels the trees see (None: all)

    def predict(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        """Level map ``(n, n)`` uint8; cells with no elevation get no level."""
        n = features.shape[-1]
        seen = features if self.keep is None else features[self.keep]
        level = self.classifier.predict(cell_descriptors(seen, self.scales)).astype(np.uint8)
        level = level.reshape(n, n)
        level[~valid_cells(features, channels)] = Level.UNKNOWN
        return level


def fit_supervised(
    maps: list[np.ndarray],
    ground_truth: list[np.ndarray],
    scales: tuple[int, ...] = (5, 11),
    max_cells: int = 200_000,
    seed: int = 0,
    channels: tuple[str, ...] | None = None,
    drop: tuple[str, ...] = (),
) -> SupervisedModel:
    """Fit on the cells of ``maps`` (each ``(C, n, n)``, channels named ``channels``) whose
    ground truth is known, leaving out the channels named in ``drop``."""
    kept = kept_channels(channels, drop)
    xs, ys = [], []
    for features, gt in zip(maps, ground_truth, strict=True):
        known = (gt != Level.UNKNOWN).ravel()
        seen = features if kept is None else features[kept]
        xs.append(cell_descriptors(seen, scales)[known])
        ys.append(gt.ravel()[known])
    x, y = np.concatenate(xs), np.concatenate(ys)
    if len(y) == 0:
        raise ValueError("no cell with a known ground truth to fit the supervised classifier")
    rng = np.random.default_rng(seed)
    if len(y) > max_cells:
        keep = rng.choice(len(y), max_cells, replace=False)
        x, y = x[keep], y[keep]
    classifier = HistGradientBoostingClassifier(max_iter=200, random_state=seed)
    classifier.fit(x, y)
    return SupervisedModel(classifier, scales, kept)

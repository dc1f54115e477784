"""PA, per-level IoU, mIoU and coverage of one confusion matrix over all frames (docs/design.md §9).

The matrix ``counts[g, p]`` counts scored cells (ground truth ``g`` ∈ {0, 1, 2}, i.e. not
``Level.UNKNOWN``) by prediction ``p`` ∈ {0, 1, 2, 3}, where column 3 holds the cells the method
left without a prediction (``pred == Level.UNKNOWN``). Such a cell is wrong:

- PA = Σ_g counts[g, g] / Σ counts (all scored cells);
- IoU_l = counts[l, l] / (Σ_p counts[l, p] + Σ_g counts[g, l] − counts[l, l]): an unpredicted
  cell of ground truth l is a false negative of l; a level with neither ground truth nor
  prediction has no IoU (NaN) and is left out of mIoU, the mean of the others;
- coverage = predicted scored cells / scored cells.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from terracld.data.ontology import LEVEL_NAMES, Level

N_LEVELS = 3
NO_PREDICTION = N_LEVELS  # column of the cells left without a prediction


@dataclass(frozen=True)
class Scores:
    """The metrics of a confusion matrix; IoUs per level by name."""

    pa: float
    miou: float
    coverage: float
    traversable: float  # IoU of Level.TRAVERSABLE
    risky: float  # IoU of Level.RISKY
    non_traversable: float  # IoU of Level.NON_TRAVERSABLE
    n_scored: int  # cells with a known ground truth

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


@dataclass
class ConfusionMatrix:
    """Counts ``(3, 4)`` int64: rows ground-truth level, columns predicted level or none."""

    counts: np.ndarray = field(default_factory=lambda: np.zeros((N_LEVELS, N_LEVELS + 1), np.int64))

    def update(self, gt: np.ndarray, pred: np.ndarray) -> None:
        """Add one frame: level maps ``gt`` and ``pred`` of the same shape (values in Level)."""
        if gt.shape != pred.shape:
            raise ValueError(f"ground truth {gt.shape} and prediction {pred.shape} differ")
        scored = gt != Level.UNKNOWN
        g = gt[scored].astype(np.int64)
        p = pred[scored].astype(np.int64)
        p = np.where(p == Level.UNKNOWN, NO_PREDICTION, p)
        if g.size and (g.max() >= N_LEVELS or p.max() > NO_PREDICTION or min(g.min(), p.min()) < 0):
            raise ValueError("level maps hold values other than 0, 1, 2 and 255")
        flat = g * (N_LEVELS + 1) + p
        self.counts += np.bincount(flat, minlength=self.counts.size).reshape(self.counts.shape)

    def __add__(self, other: ConfusionMatrix) -> ConfusionMatrix:
        return ConfusionMatrix(self.counts + other.counts)

    def iou(self) -> np.ndarray:
        """IoU ``(3,)`` per level, NaN for a level with no cell in ground truth or prediction."""
        tp = np.diag(self.counts[:, :N_LEVELS]).astype(np.float64)
        union = self.counts.sum(axis=1) + self.counts[:, :N_LEVELS].sum(axis=0) - tp
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(union > 0, tp / union, np.nan)

    def scores(self) -> Scores:
        total = int(self.counts.sum())
        correct = float(np.trace(self.counts[:, :N_LEVELS]))
        predicted = float(self.counts[:, :N_LEVELS].sum())
        iou = self.iou()
        valid = ~np.isnan(iou)
        named = {LEVEL_NAMES[Level(lv)]: float(iou[lv]) for lv in range(N_LEVELS)}
        return Scores(
            pa=correct / total if total else float("nan"),
            miou=float(iou[valid].mean()) if valid.any() else float("nan"),
            coverage=predicted / total if total else float("nan"),
            n_scored=total,
            **named,
        )

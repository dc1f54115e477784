"""What the drive showed: quantiles of the driven cells and the travel cost scaled on them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from terracld.mapping.cost import fit_scales, scaled_cost

# The drive limit's scales and threshold are read at this quantile of the driven cells: nearly
# everything the vehicle drove, without its few worst cells.
LIMIT_QUANTILE = 0.99


@dataclass(frozen=True)
class DriveLimit:
    """The travel cost of ``mapping/cost.py``, scaled on the driven cells: ``scales`` are the
    ``quantile`` of the slope, step and roughness terms over the driven cells of the key frames,
    ``threshold`` the ``quantile`` of the summed cost over them."""

    scales: tuple[float, float, float]  # q_θ (rad), q_s (m), q_r (m)
    quantile: float
    threshold: float

    def as_dict(self) -> dict[str, Any]:
        return {"scales": list(self.scales), "quantile": self.quantile, "threshold": self.threshold}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DriveLimit:
        scales = tuple(float(s) for s in d["scales"])
        return cls(scales, float(d["quantile"]), float(d["threshold"]))  # type: ignore[arg-type]

    def cost(self, features: np.ndarray, channels: Sequence[str]) -> np.ndarray:
        """``(n, n)`` the travel cost of every cell of ``features (C, n, n)``."""
        return scaled_cost(features, tuple(channels), self.scales)

    def ratio(self, features: np.ndarray, channels: Sequence[str]) -> np.ndarray:
        """``(n, n)`` float32: the cost over the drive's threshold."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return (self.cost(features, channels) / self.threshold).astype(np.float32)


def drive_limit(
    features: Sequence[np.ndarray],  # each (C, n, n)
    positives: Sequence[np.ndarray],  # each (n, n) bool, the driven cells
    channels: Sequence[str],
    quantile: float = LIMIT_QUANTILE,
) -> DriveLimit | None:
    """The :class:`DriveLimit` of the driven cells (None when no driven cell has an elevation)."""
    try:
        scales, threshold = fit_scales(features, positives, tuple(channels), quantile)
    except ValueError:
        return None
    return DriveLimit(scales, quantile, threshold)


def driven_quantile(values: np.ndarray, quantile: float) -> float:
    """The ``quantile`` of the finite ``values`` of the driven cells (NaN without any)."""
    values = values[np.isfinite(values)]
    return float(np.quantile(values, quantile)) if len(values) else float("nan")

"""The rule-based baseline: a geometric travel cost with thresholds learnt from driven cells.

A cost from slope, step height and roughness of the elevation map, with its scales and
thresholds taken from the driven cells:

    c(cell) = θ_n / q_θ + s / q_s + r / q_r

where θ_n is the normal angle of the predicted surface, s the step height (largest absolute
difference of the predicted elevation μ to its 8 neighbours), r the roughness (observed standard
deviation √Σ̂), and q_θ, q_s, q_r the ``quantile`` of each term over the driven (positive)
cells of the training frames. The thresholds are

    traversable       c ≤ t₁,   t₁ = the ``quantile`` of c over driven cells
    risky        t₁ < c ≤ t₂,   t₂ = ``risky_factor`` · t₁
    non-traversable   c > t₂

Unobserved cells whose elevation was not predicted get no level (``Level.UNKNOWN``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terracld.data.ontology import Level
from terracld.mapping.cost import cost_terms, fit_scales, scaled_cost, step_height, valid_cells

__all__ = ["QUANTILE", "RuleModel", "cost_terms", "fit_rule", "step_height", "valid_cells"]

QUANTILE = 0.95  # of the driven cells: q of each term and t₁ take all the drive but outliers


@dataclass(frozen=True)
class RuleModel:
    """Scales and thresholds fitted on the driven cells."""

    scales: tuple[float, float, float]  # q_θ (rad), q_s (m), q_r (m)
    t_traversable: float
    t_risky: float

    def cost(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        return scaled_cost(features, channels, self.scales)  # (n, n)

    def predict(self, features: np.ndarray, channels: tuple[str, ...]) -> np.ndarray:
        """Level map ``(n, n)`` uint8 (``Level`` codes)."""
        cost = self.cost(features, channels)
        level = np.full(cost.shape, Level.NON_TRAVERSABLE, np.uint8)
        level[cost <= self.t_risky] = Level.RISKY
        level[cost <= self.t_traversable] = Level.TRAVERSABLE
        level[~valid_cells(features, channels)] = Level.UNKNOWN
        return level


def fit_rule(
    maps: list[np.ndarray],
    positives: list[np.ndarray],
    channels: tuple[str, ...],
    quantile: float = QUANTILE,
    risky_factor: float = 3.0,
    eps: float = 1e-3,
) -> RuleModel:
    """Fit the scales and thresholds on the driven cells of ``maps`` (each ``(C, n, n)``)."""
    scales, t1 = fit_scales(maps, positives, channels, quantile, eps)
    return RuleModel(scales=scales, t_traversable=t1, t_risky=risky_factor * t1)

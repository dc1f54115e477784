"""How the reports' Markdown tables write a figure."""

from __future__ import annotations

import math


def number(value: float | None) -> str:
    """A score to four decimals; ``–`` where there is none (None or NaN)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.4f}"

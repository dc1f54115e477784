"""Constrained field types shared by the configuration models (one check, one message each)."""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator


def _positive(value: float) -> float:
    if not value > 0:
        raise ValueError(f"must be positive, got {value}")
    return value


def _non_negative(value: float) -> float:
    if value < 0:
        raise ValueError(f"must be >= 0, got {value}")
    return value


def _at_least_one(value: int) -> int:
    if value < 1:
        raise ValueError(f"must be >= 1, got {value}")
    return value


def _unit_interval(value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"must lie in [0, 1], got {value}")
    return value


PositiveFloat = Annotated[float, AfterValidator(_positive)]
NonNegativeFloat = Annotated[float, AfterValidator(_non_negative)]
NonNegativeInt = Annotated[int, AfterValidator(_non_negative)]
CountInt = Annotated[int, AfterValidator(_at_least_one)]  # >= 1
UnitFloat = Annotated[float, AfterValidator(_unit_interval)]

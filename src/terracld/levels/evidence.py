"""Per-cell evidence of a trained model's classes: what the level policy reads of each cell.

For every cell the policy needs its class and four numbers: δz (max − min observed z, m), the
penetration ρ = √Σ̂ / δz, the normal angle θ_n of the predicted surface (rad) and the travel
cost of the rule baseline over the drive's threshold (``DriveLimit``). A ``CellTable`` holds them
for many cells at once, with the observed flag and, where known, the driven flag or the
ground-truth level; it is saved beside a model (``class_cells.npz``: the key frames) and beside
an experiment's scores (``cells_validation.npz``, ``cells_test.npz``), so a level policy can be
applied to a trained partition without predicting again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from terracld.data.ontology import Level
from terracld.io import atomic_write_with
from terracld.mapping.features import observed_mask

STATS_FRAMES = 10  # key frames (spread) whose cells judge each class (levels/fit.py)


@dataclass(frozen=True)
class CellTable:
    """Cells of one or more frames, one entry each (all arrays ``(P,)``)."""

    cls: np.ndarray  # uint8 class, 255 none
    observed: np.ndarray  # bool, the cell holds points (δz, ρ are measured)
    dz: np.ndarray  # float32 m
    penetration: np.ndarray  # float32
    slope: np.ndarray  # float32 rad
    cost: np.ndarray  # float32, cost / the drive's threshold; NaN without a drive limit
    driven: np.ndarray  # bool, a positive cell (False where unknown)
    truth: np.ndarray  # uint8 ground-truth Level (255 where unknown)

    def __len__(self) -> int:
        return len(self.cls)

    def select(self, mask: np.ndarray) -> CellTable:
        return CellTable(**{f.name: getattr(self, f.name)[mask] for f in fields(self)})

    def save(self, path: str | Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self)}
        atomic_write_with(path, lambda tmp: _savez(tmp, arrays))

    @classmethod
    def load(cls, path: str | Path) -> CellTable:
        with np.load(path) as data:
            return cls(**{f.name: data[f.name] for f in fields(cls)})

    @classmethod
    def concat(cls, tables: Sequence[CellTable]) -> CellTable:
        if not tables:
            return empty_table()
        return cls(
            **{f.name: np.concatenate([getattr(t, f.name) for t in tables]) for f in fields(cls)}
        )


def _savez(tmp: Path, arrays: dict[str, np.ndarray]) -> None:
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def empty_table() -> CellTable:
    f, b, u = np.zeros(0, np.float32), np.zeros(0, bool), np.zeros(0, np.uint8)
    return CellTable(u, b, f, f, f, f, b, u)


def cell_numbers(
    features: np.ndarray, channels: Sequence[str], limit: Any = None
) -> dict[str, np.ndarray]:
    """``(n, n)`` float32 maps of δz, ρ, θ_n and cost / threshold of one F_t ``(C, n, n)``
    (NaN where the channel or the drive limit is missing)."""
    names = list(channels)
    shape = features.shape[1:]
    nan = np.full(shape, np.nan, np.float32)

    def channel(name: str) -> np.ndarray:
        return features[names.index(name)].astype(np.float32) if name in names else nan

    dz, var = channel("dz"), channel("var_obs")
    pen = np.sqrt(np.maximum(var, 0.0)) / np.maximum(dz, 1e-3)
    cost = nan if limit is None else limit.ratio(features, names)
    return {
        "dz": dz,
        "penetration": pen.astype(np.float32),
        "slope": channel("normal_angle"),
        "cost": np.asarray(cost, np.float32),
    }


def frame_cells(
    features: np.ndarray,  # (C, n, n), last channel the observed mask
    channels: Sequence[str],
    classes: np.ndarray,  # (n, n) uint8, 255 none
    mask: np.ndarray,  # (n, n) bool, the cells to keep
    limit: Any = None,  # DriveLimit or None
    driven: np.ndarray | None = None,  # (n, n) bool
    truth: np.ndarray | None = None,  # (n, n) uint8 Level
) -> CellTable:
    """The cells of one frame under ``mask``."""
    numbers = cell_numbers(features, channels, limit)
    shape = classes.shape
    driven = np.zeros(shape, bool) if driven is None else np.asarray(driven, bool)
    truth = (
        np.full(shape, Level.UNKNOWN, np.uint8) if truth is None else np.asarray(truth, np.uint8)
    )
    return CellTable(
        cls=np.asarray(classes, np.uint8)[mask],
        observed=observed_mask(features)[mask],
        driven=driven[mask],
        truth=truth[mask],
        **{k: v[mask] for k, v in numbers.items()},
    )

"""Grid maps on disk: one compressed ``.npz`` per frame with the arrays and their grid."""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from terracld.errors import InputError
from terracld.io import atomic_write_with, require_complete
from terracld.mapping.grid import LocalGrid

GRID_KEYS = ("x0", "y0", "cell_size", "n")


def save_grid_map(path: str | Path, grid: LocalGrid, frame: int, **arrays: np.ndarray) -> None:
    """Write ``arrays`` (each ``(n, n, ...)``), ``frame`` and the grid as a compressed npz."""
    meta = {"x0": grid.x0, "y0": grid.y0, "cell_size": grid.cell_size, "n": grid.n}
    atomic_write_with(path, lambda tmp: np.savez_compressed(tmp, frame=frame, **meta, **arrays))


def load_grid_map(path: str | Path) -> tuple[LocalGrid, dict[str, np.ndarray]]:
    """The grid and the arrays of a file written by :func:`save_grid_map`."""
    require_complete(Path(path).parent)
    try:
        with np.load(path, allow_pickle=False) as data:
            grid = LocalGrid(
                float(data["x0"]), float(data["y0"]), float(data["cell_size"]), int(data["n"])
            )
            arrays = {k: data[k] for k in data.files if k not in GRID_KEYS}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise InputError(path, f"not a grid map written by terracld ({exc})") from None
    return grid, arrays

"""Fig. 4-like pictures: the positive cells G_p over a height image of the terrain.

Maps are drawn in the world's axes, x to the right and y up (``imshow`` of the transposed
``[i, j]`` array, ``origin="lower"``), so a picture reads like a map of the drive, with a scale
bar in metres, the vehicle's position and heading, and a legend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.io import atomic_write_with
from terracld.mapping.grid import LocalGrid
from terracld.picture import data_direction, draw_scale_bar, draw_vehicle, legend_handles

POSITIVE_RGBA = (1.0, 0.1, 0.1, 0.55)  # colour of a positive cell over the terrain
FIGURE_INCHES = 6.0
DPI = 110


def max_height_image(xyz: np.ndarray, grid: LocalGrid, z_ground: float) -> np.ndarray:
    """Highest point of each cell relative to ``z_ground`` (m), ``(n, n)``; NaN where empty."""
    i, j, inside = grid.cell_of(xyz[:, :2])
    flat = i[inside] * grid.n + j[inside]
    out = np.full(grid.n * grid.n, -np.inf)
    np.maximum.at(out, flat, xyz[inside, 2] - z_ground)
    out[np.isinf(out)] = np.nan
    return out.reshape(grid.n, grid.n)


def extent(grid: LocalGrid) -> tuple[float, float, float, float]:
    """``imshow`` extent (x0, x1, y0, y1) of ``grid`` in world metres."""
    side = grid.n * grid.cell_size
    return (grid.x0, grid.x0 + side, grid.y0, grid.y0 + side)


def render_positive_overlay(
    path: str | Path,
    background: np.ndarray,
    positive: np.ndarray,
    grid: LocalGrid,
    title: str,
    vehicle_xy: tuple[float, float] | None = None,
    background_label: str = "height (m)",
    vehicle_yaw: float | None = None,  # rad, the vehicle's world heading
) -> None:
    """Write a PNG: ``background: (n, n)`` (NaN blank) in grey, ``positive: (n, n)`` in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(FIGURE_INCHES, FIGURE_INCHES * 0.85), dpi=DPI)
    finite = background[np.isfinite(background)]
    lo, hi = np.percentile(finite, [2, 98]) if finite.size else (0.0, 1.0)
    im = ax.imshow(
        background.T,
        origin="lower",
        extent=extent(grid),
        cmap="gray",
        vmin=lo,
        vmax=max(hi, lo + 1e-3),
    )
    overlay = np.zeros((*positive.shape, 4))
    overlay[positive] = POSITIVE_RGBA
    ax.imshow(
        overlay.transpose(1, 0, 2), origin="lower", extent=extent(grid), interpolation="nearest"
    )
    handles = legend_handles([(POSITIVE_RGBA[:3], "positive cell (wheel tracks)")])
    if vehicle_xy is not None:
        direction = None if vehicle_yaw is None else data_direction(vehicle_yaw)
        side = grid.n * grid.cell_size
        draw_vehicle(ax, *vehicle_xy, direction, size=0.06 * side, label="vehicle at t, heading")
        handles += ax.get_legend_handles_labels()[0][-1:]
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.9)
    draw_scale_bar(ax)
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=background_label)
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")
    ax.set_title(f"{title}\npositive cells (red): {int(positive.sum())}", fontsize=9)
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)

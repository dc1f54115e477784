"""Fig. 9a-like pictures: a level map (traversable / risky / non-traversable / unknown).

Drawn in the world's axes, x to the right and y up, as :mod:`terracld.labels.positive_pictures`,
with the legend of the levels, a scale bar in metres and the vehicle's position and heading.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.data.ontology import Level
from terracld.io import atomic_write_with
from terracld.labels.positive_pictures import DPI, FIGURE_INCHES, extent
from terracld.mapping.grid import LocalGrid
from terracld.picture import data_direction, draw_scale_bar, draw_vehicle

# Colours of the levels (RGB), with their legend names.
LEVEL_COLOURS: dict[Level, tuple[tuple[float, float, float], str]] = {
    Level.TRAVERSABLE: ((0.30, 0.69, 0.29), "traversable"),
    Level.RISKY: ((1.00, 0.70, 0.10), "risky"),
    Level.NON_TRAVERSABLE: ((0.84, 0.15, 0.16), "non-traversable"),
    Level.UNKNOWN: ((0.93, 0.93, 0.93), "unknown"),
}


def level_rgb(levels: np.ndarray) -> np.ndarray:
    """``levels: (n, n)`` uint8 as colours ``(n, n, 3)`` float."""
    lut = np.zeros((256, 3))
    for level, (rgb, _) in LEVEL_COLOURS.items():
        lut[level] = rgb
    return lut[levels]


def render_levels(
    path: str | Path,
    levels: np.ndarray,
    grid: LocalGrid,
    title: str,
    vehicle_xy: tuple[float, float] | None = None,
    vehicle_yaw: float | None = None,  # rad, the vehicle's world heading
) -> None:
    """Write a PNG of the level map ``levels: (n, n)`` with a legend and the level shares."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    fig, ax = plt.subplots(figsize=(FIGURE_INCHES, FIGURE_INCHES), dpi=DPI)
    rgb = level_rgb(levels)  # (n, n, 3)
    ax.imshow(rgb.transpose(1, 0, 2), origin="lower", extent=extent(grid), interpolation="nearest")
    if vehicle_xy is not None:
        direction = None if vehicle_yaw is None else data_direction(vehicle_yaw)
        side = grid.n * grid.cell_size
        draw_vehicle(ax, *vehicle_xy, direction, size=0.06 * side, label="vehicle, heading")
    draw_scale_bar(ax)
    handles = ax.get_legend_handles_labels()[0] + [
        Patch(
            facecolor=rgb_, edgecolor="0.4", label=f"{name} ({100 * np.mean(levels == lv):.1f} %)"
        )
        for lv, (rgb_, name) in LEVEL_COLOURS.items()
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)

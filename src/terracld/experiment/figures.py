"""Pictures of an experiment: level maps side by side (like the paper's Fig. 9), each with a
scale bar in metres and the vehicle's position and heading, and the levels' legend."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.evaluation.level_pictures import LEVEL_COLOURS, level_rgb
from terracld.experiment.methods import display_name
from terracld.io import atomic_write_with
from terracld.labels.positive_pictures import extent
from terracld.mapping.grid import LocalGrid
from terracld.picture import data_direction, draw_scale_bar, draw_vehicle


def render_side_by_side(
    path: str | Path,
    maps: dict[str, np.ndarray],
    grid: LocalGrid,
    title: str,
    vehicle_yaw: float | None = None,  # rad, the vehicle's world heading
) -> None:
    """One panel per map (``"gt"`` first, then the methods), a shared legend.

    The vehicle stands in the centre cell of ``grid`` (grids are centred on it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    names = list(maps)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.6), dpi=100)
    axes = np.atleast_1d(axes)
    side = grid.n * grid.cell_size
    centre_x = grid.x0 + (grid.n // 2 + 0.5) * grid.cell_size
    centre_y = grid.y0 + (grid.n // 2 + 0.5) * grid.cell_size
    for ax, name in zip(axes, names, strict=True):
        rgb = level_rgb(maps[name]).transpose(1, 0, 2)  # (n_y, n_x, 3): y up, x right
        ax.imshow(rgb, origin="lower", extent=extent(grid), interpolation="nearest")
        ax.set_title("ground truth" if name == "gt" else display_name(name), fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        direction = None if vehicle_yaw is None else data_direction(vehicle_yaw)
        draw_vehicle(ax, centre_x, centre_y, direction, size=0.08 * side, label="vehicle, heading")
        draw_scale_bar(ax)
    handles = [
        Patch(facecolor=rgb, edgecolor="0.4", label=label) for rgb, label in LEVEL_COLOURS.values()
    ] + axes[0].get_legend_handles_labels()[0]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)

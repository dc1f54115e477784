"""Pictures of an experiment: level maps side by side (like the paper's Fig. 9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.evaluation.render import LEVEL_COLOURS, level_rgb
from terracld.experiment.paper import METHOD_NAMES
from terracld.io import atomic_write_with
from terracld.labels.render import extent
from terracld.mapping.grid import LocalGrid


def render_side_by_side(
    path: str | Path, maps: dict[str, np.ndarray], grid: LocalGrid, title: str
) -> None:
    """One panel per map (``"gt"`` first, then the methods), a shared legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    names = list(maps)
    fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.6), dpi=100)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, names, strict=True):
        rgb = level_rgb(maps[name]).transpose(1, 0, 2)  # (n_y, n_x, 3): y up, x right
        ax.imshow(rgb, origin="lower", extent=extent(grid), interpolation="nearest")
        ax.set_title("ground truth" if name == "gt" else METHOD_NAMES.get(name, name), fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [
        Patch(facecolor=rgb, edgecolor="0.4", label=label) for rgb, label in LEVEL_COLOURS.values()
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)

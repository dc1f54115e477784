"""The picture of one learned class for ``terracld classes``: the height around its typical
cells, a side view of them and the map of the frame holding most of its cells."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from terracld.data.ontology import NO_CLASS
from terracld.levels.file import NAME_OF
from terracld.levels.report import (
    HALF,
    TYPICAL,
    PredictedFrame,
    TypicalCell,
    height_patch,
    richest_frame,
)
from terracld.mapping.features import observed_mask

CELL_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf")
OTHER_GREY = (0.62, 0.62, 0.62)
UNOBSERVED = (0.95, 0.95, 0.95)


def draw_class_picture(
    path: str | Path,
    c: int,
    level: int,
    frames: Sequence[PredictedFrame],
    channels: Sequence[str],
    typical: Sequence[TypicalCell],
) -> None:
    """``path``: class ``c``'s picture (matplotlib, Agg): the height around its typical cells
    on one colour scale, a side view of them and the map of the frame where it has the most
    cells, this class in its colour and the others grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from terracld.io import atomic_write_with
    from terracld.labels.positive_pictures import extent
    from terracld.picture import (
        class_colour,
        data_direction,
        draw_scale_bar,
        draw_vehicle,
        legend_handles,
    )

    name = NAME_OF.get(int(level), str(level)).replace("_", "-")
    fig = plt.figure(figsize=(12.0, 8.0), dpi=80)
    fig.suptitle(f"class {c}: {name}", fontsize=12)
    grid_spec = fig.add_gridspec(2, TYPICAL + 1, height_ratios=(1.0, 2.2),
                                 width_ratios=(*([1.0] * TYPICAL), 0.08))  # fmt: skip
    patches = [height_patch(frames[t.index].features, channels, t) for t in typical]
    cell_size = frames[0].grid.cell_size if frames else 0.2
    side = (HALF + 0.5) * cell_size
    drawn = [p for p in patches if p is not None]
    image = None
    if drawn:
        scale = max(float(np.nanmax(np.abs(p[0]))) if np.isfinite(p[0]).any() else 0.0
                    for p in drawn)  # fmt: skip
        scale = max(scale, 0.05)
        for k, (cell, patch) in enumerate(zip(typical, patches, strict=True)):
            ax = fig.add_subplot(grid_spec[0, k])
            ax.set_xticks([])
            ax.set_yticks([])
            if patch is None:
                continue
            image = ax.imshow(patch[0].T, origin="lower", extent=(-side, side, -side, side),
                              cmap="coolwarm", vmin=-scale, vmax=scale,
                              interpolation="nearest")  # fmt: skip
            ax.axhline(0.0, color=CELL_COLOURS[k], lw=1.0, ls="--")
            ax.plot([0.0], [0.0], marker="+", color="black", markersize=8)
            frame = frames[cell.index].frame
            ax.set_title(f"frame {frame}, δz {cell.dz:.2f} m", fontsize=8, color=CELL_COLOURS[k])
        colour_bar = fig.colorbar(image, cax=fig.add_subplot(grid_spec[0, TYPICAL]))
        colour_bar.set_label("height − centre (m)", fontsize=8)
    else:
        ax = fig.add_subplot(grid_spec[0, :TYPICAL])
        ax.axis("off")
        note = "no height channel" if typical else f"no cell of class {c} in the chosen frames"
        ax.text(0.5, 0.5, note, ha="center", va="center", fontsize=11)

    profile = fig.add_subplot(grid_spec[1, :3])
    offsets = (np.arange(2 * HALF + 1) - HALF) * cell_size
    for k, patch in enumerate(patches):
        if patch is None:
            continue
        surface, low, high = (a[:, HALF] for a in patch)  # along world x through the centre
        colour = CELL_COLOURS[k]
        profile.fill_between(offsets, low, high, color=colour, alpha=0.18, lw=0)
        profile.plot(offsets, surface, color=colour, lw=1.5, marker=".")
    if not drawn:
        profile.axis("off")
    profile.axhline(0.0, color="0.3", lw=0.6)
    profile.set_xlabel("world x offset from the cell (m)")
    profile.set_ylabel("height − centre (m)")
    profile.set_title("surface and observed height span (line: μ; band: μ̂ ± δz/2)", fontsize=9)

    view = fig.add_subplot(grid_spec[1, 3:])
    richest = richest_frame(frames, c)
    if richest is None:
        view.axis("off")
        view.text(0.5, 0.5, f"no cell of class {c} in the chosen frames", ha="center",
                  va="center", fontsize=11)  # fmt: skip
    else:
        f = frames[richest]
        observed = observed_mask(f.features)
        rgb = np.empty((*f.classes.shape, 3))
        rgb[:] = UNOBSERVED
        rgb[observed & (f.classes != NO_CLASS)] = OTHER_GREY
        colour = tuple(v / 255 for v in class_colour(c))
        rgb[f.classes == c] = colour
        view.imshow(rgb.transpose(1, 0, 2), origin="lower", extent=extent(f.grid),
                    interpolation="nearest")  # fmt: skip
        for k, cell in enumerate(typical):
            if cell.index == richest:
                x = f.grid.x0 + (cell.i + 0.5) * f.grid.cell_size
                y = f.grid.y0 + (cell.j + 0.5) * f.grid.cell_size
                view.plot([x], [y], marker="o", mfc="none", mec=CELL_COLOURS[k], ms=9, mew=2)
        centre = (f.grid.n // 2 + 0.5) * f.grid.cell_size
        direction = None if f.yaw is None else data_direction(f.yaw)
        size = 0.06 * f.grid.n * f.grid.cell_size
        draw_vehicle(view, f.grid.x0 + centre, f.grid.y0 + centre, direction, size,
                     label="vehicle, heading" if direction is not None else "vehicle")  # fmt: skip
        draw_scale_bar(view)
        share = 100.0 * float((f.classes == c).sum()) / max(int(observed.sum()), 1)
        entries = [(colour, f"class {c} ({share:.1f} %)"), (OTHER_GREY, "other classes"),
                   (UNOBSERVED, "unobserved")]  # fmt: skip
        handles = view.get_legend_handles_labels()[0] + legend_handles(entries)
        view.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.9)
        view.set_xlabel("world x (m)")
        view.set_ylabel("world y (m)")
        view.set_title(f"frame {f.frame}: class {c} among the classes", fontsize=9)
    fig.tight_layout()
    atomic_write_with(path, lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


# --- text ----------------------------------------------------------------------------------

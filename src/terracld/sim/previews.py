"""PNG previews: the world from above with its routes, and one scan coloured by class.

Both carry a scale bar in metres and the vehicle (where each route starts, with its heading;
the sensor of the scan), beside the legend of the classes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.data.ontology import RELLIS3D
from terracld.io import atomic_path
from terracld.picture import draw_scale_bar, draw_vehicle
from terracld.sim.world import World

# The RELLIS-3D palette (RGB), by class name.
PALETTE: dict[str, tuple[int, int, int]] = {
    "void": (0, 0, 0),
    "dirt": (108, 64, 20),
    "grass": (0, 102, 0),
    "tree": (0, 255, 0),
    "pole": (0, 153, 153),
    "water": (0, 128, 255),
    "sky": (0, 0, 255),
    "vehicle": (255, 255, 0),
    "object": (255, 0, 127),
    "asphalt": (64, 64, 64),
    "building": (255, 0, 0),
    "log": (102, 0, 0),
    "person": (204, 153, 255),
    "fence": (102, 0, 204),
    "bush": (255, 153, 204),
    "concrete": (170, 170, 170),
    "barrier": (41, 121, 255),
    "puddle": (134, 255, 239),
    "mud": (99, 66, 34),
    "rubble": (110, 22, 138),
}


def _lut() -> np.ndarray:
    lut = np.full((65536, 3), 0.5)
    for cid, name in RELLIS3D.items():
        lut[cid] = np.array(PALETTE.get(name, (128, 128, 128))) / 255.0
    return lut


def _legend(ax, ids: np.ndarray) -> None:
    from matplotlib.patches import Patch

    handles = [
        Patch(color=np.array(PALETTE[RELLIS3D[int(c)]]) / 255, label=RELLIS3D[int(c)])
        for c in ids
        if int(c) in RELLIS3D
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=6, framealpha=0.8)


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})


def render_world(world: World, routes: list[np.ndarray], names: list[str], path: Path) -> None:
    """Top-down classes with hillshade, each route ``(F, 2)`` drawn and named."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = world.grid
    classes = world.class_raster()
    rgb = _lut()[classes]  # (n, n, 3)
    gy, gx = np.gradient(world.ground.height, grid.cell)
    shade = np.clip(0.8 + 0.6 * (-gx - gy) / np.sqrt(2), 0.4, 1.2)[..., None]
    extent = (
        grid.x0 - grid.cell / 2,
        grid.x0 + (grid.n - 0.5) * grid.cell,
        grid.y0 - grid.cell / 2,
        grid.y0 + (grid.n - 0.5) * grid.cell,
    )
    fig, ax = plt.subplots(figsize=(8, 8))
    ax.imshow(np.clip(rgb * shade, 0, 1), origin="lower", extent=extent)
    for xy, name, colour in zip(
        routes, names, ("yellow", "cyan", "magenta", "orange"), strict=False
    ):
        ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.5, label=f"sequence {name}")
        ahead = xy[min(len(xy) - 1, 5)] - xy[0]
        heading = (float(ahead[0]), float(ahead[1])) if np.any(ahead) else None
        draw_vehicle(ax, *xy[0], heading, size=0.03 * grid.n * grid.cell, label=None)
    _legend(ax, np.unique(classes))
    draw_scale_bar(ax)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{world.style} world; routes start at the arrows (the vehicle's heading)")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def render_scan(points: np.ndarray, labels: np.ndarray, beams: int, path: Path, title: str) -> None:
    """A scan ``points: (R, 4)`` from above and as a range image (beams × columns) by class."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lut = _lut()
    sem = (labels & 0xFFFF).astype(np.int64)
    valid = np.any(points[:, :3] != 0, axis=1)
    fig, (top, image) = plt.subplots(2, 1, figsize=(10, 11), height_ratios=(3, 1))
    top.scatter(points[valid, 0], points[valid, 1], s=0.2, c=lut[sem[valid]], linewidths=0)
    top.set_aspect("equal")
    top.set_xlim(-40, 40)
    top.set_ylim(-40, 40)
    top.set_facecolor("0.9")
    top.set_title(title)
    _legend(top, np.unique(sem[valid]))
    draw_vehicle(top, 0.0, 0.0, (1.0, 0.0), size=4.0, label=None)  # the sensor, x forward
    draw_scale_bar(top)
    columns = len(points) // beams
    img = lut[sem].reshape(columns, beams, 3).transpose(1, 0, 2)  # (beams, columns, 3)
    img[~valid.reshape(columns, beams).T] = 1.0
    image.imshow(img, aspect="auto", interpolation="nearest")
    image.set_xlabel("column")
    image.set_ylabel("beam")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)

"""The map export of ``terracld stream``: arrays in the world frame, PNGs ROS's map_server loads.

Format (``docs/stream.md``): per frame ``P_NNNNNN.npz`` holding

=============== =============== ==========================================================
key             dtype, shape    meaning
=============== =============== ==========================================================
``version``     int64 ()        export format version, 1
``level``       uint8 (n, n)    Level: 0 traversable, 1 risky, 2 non-traversable, 255 unknown
``class``       uint8 (n, n)    the learner's class (0 … K−1), 255 unknown
``confidence``  float32 (n, n)  probability of that class, 0 unknown
``x0``, ``y0``  float64 ()      m, world x, y of the corner of cell (0, 0)
``resolution``  float64 ()      m, side of a cell (also as ``cell_size``)
``n``           int64 ()        cells a side
``frame``       int64 ()        frame number in its sequence
``stamp``       float64 ()      s, the scan's timestamp (NaN when the data has none)
``frame_id``    str ()          name of the world frame (``stream.map_frame``)
``levels``      uint8 (K,)      class -> level table
``pose``        float64 (4, 4)  the LiDAR's pose (sensor -> world)
=============== =============== ==========================================================

Arrays are indexed ``[i, j]``, i along world x, j along world y (``mapping/grid.py``); cell
``(i, j)`` covers ``[x0 + i·r, x0 + (i+1)·r) × [y0 + j·r, y0 + (j+1)·r)``. The PNGs are
north-up as map_server reads them: image row 0 is the largest y, column 0 the smallest x, so
``image = level.T[::-1]``; the YAML sidecar's ``origin`` is the world pose of the lower-left
pixel's corner, ``[x0, y0, 0]``. The colour picture beside it is for a person: the same
north-up map at ``COLOUR_SCALE`` pixels a cell, its map in the upper-left corner, with a scale
bar, the vehicle's position and heading, and a legend panel on the right.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from terracld.data.ontology import Level
from terracld.evaluation.level_pictures import LEVEL_COLOURS
from terracld.io import atomic_path, atomic_write_text, atomic_write_with
from terracld.mapping.grid import LocalGrid
from terracld.picture import annotate_image, pixel_direction, yaw_of

VERSION = 1
# map_server "scale" mode: occupancy = (255 − grey) / 255, transparent pixels unknown.
COST_GREY = {Level.TRAVERSABLE: 255, Level.RISKY: 128, Level.NON_TRAVERSABLE: 0}
# Unknown cells: transparent, and a grey between the thresholds, because ROS 1 map_server
# thresholds the grey before it looks at alpha (Nav2 looks at alpha first).
UNKNOWN_GREY = 128
FREE_THRESH, OCCUPIED_THRESH = 0.25, 0.65  # risky (occupancy 0.5): cost 62 (Nav2), 61 (ROS 1)
COLOUR_SCALE = 2  # pixels a cell side in the colour picture (the cost image: one)
MAX_COLOUR_SIDE = 2000  # pixels; larger maps (a long global map) get one pixel a cell


def export_filename(frame: int) -> str:
    return f"P_{frame:06d}.npz"


def export_arrays(
    cls: np.ndarray,  # (n, n) uint8
    level: np.ndarray,  # (n, n) uint8
    confidence: np.ndarray,  # (n, n) float32
    grid: LocalGrid,
    frame: int,
    levels: list[int],
    pose: np.ndarray,  # (4, 4)
    stamp: float,  # s
    frame_id: str,
) -> dict[str, np.ndarray]:
    """The arrays of one ``P_NNNNNN.npz`` (a superset of ``terracld predict``'s)."""
    return {
        "version": np.int64(VERSION),
        "level": level.astype(np.uint8),
        "class": cls.astype(np.uint8),
        "confidence": confidence.astype(np.float32),
        "x0": np.float64(grid.x0),
        "y0": np.float64(grid.y0),
        "resolution": np.float64(grid.cell_size),
        "cell_size": np.float64(grid.cell_size),
        "n": np.int64(grid.n),
        "frame": np.int64(frame),
        "stamp": np.float64(stamp),
        "frame_id": np.asarray(frame_id),
        "levels": np.asarray(levels, np.uint8),
        "pose": np.asarray(pose, np.float64),
    }


def north_up(layer: np.ndarray) -> np.ndarray:
    """``(nx, ny, ...)`` indexed [i, j] -> image ``(ny, nx, ...)``, rows from +y down to −y."""
    return np.swapaxes(layer, 0, 1)[::-1]


def level_colours(level: np.ndarray) -> np.ndarray:
    """``(..., 3)`` uint8 RGB of Level codes (``evaluation/level_pictures.py``'s colours)."""
    lut = np.zeros((256, 3), np.uint8)
    for value, (rgb, _) in LEVEL_COLOURS.items():
        lut[value] = np.round(np.asarray(rgb) * 255)
    return lut[level]


def cost_image(level: np.ndarray) -> np.ndarray:
    """``(..., 2)`` uint8 grey + alpha for map_server's scale mode (unknown transparent)."""
    grey = np.full(level.shape, UNKNOWN_GREY, np.uint8)
    for value, g in COST_GREY.items():
        grey[level == value] = g
    alpha = np.where(level == Level.UNKNOWN, 0, 255).astype(np.uint8)
    return np.stack([grey, alpha], axis=-1)


def map_yaml(image: str, resolution: float, x0: float, y0: float, colour_image: str) -> str:
    """A ROS map_server map description (ROS 1 map_server and ROS 2 nav2_map_server)."""
    return (
        f"# terracld traversability map; colour picture: {colour_image} (docs/stream.md)\n"
        f"image: {image}\n"
        "mode: scale\n"
        f"resolution: {resolution!r}\n"
        f"origin: [{x0!r}, {y0!r}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )


def _write_png(path: Path, image: np.ndarray) -> None:
    """``(h, w, 3)`` RGB or ``(h, w, 2)`` grey + alpha uint8 as a PNG."""
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(np.ascontiguousarray(image)).save(tmp, format="PNG")


def colour_picture(
    level: np.ndarray,  # (nx, ny) uint8 Level codes
    resolution: float,  # m
    x0: float,  # m, world corner of cell (0, 0)
    y0: float,
    vehicle_pose: np.ndarray | None = None,  # (4, 4) T^WB, the body's pose
) -> np.ndarray:
    """``(H, W, 3)`` uint8: the north-up colour map with scale bar, vehicle and legend."""
    scale = COLOUR_SCALE if max(level.shape) * COLOUR_SCALE <= MAX_COLOUR_SIDE else 1
    vehicle = direction = None
    if vehicle_pose is not None:
        col = (vehicle_pose[0, 3] - x0) / resolution
        row = level.shape[1] - (vehicle_pose[1, 3] - y0) / resolution
        vehicle = (float(col), float(row))
        direction = pixel_direction(yaw_of(vehicle_pose), "north_up")
    legend = [(tuple(round(255 * c) for c in rgb_), name) for rgb_, name in LEVEL_COLOURS.values()]
    rgb = north_up(level_colours(level))  # (ny, nx, 3)
    return annotate_image(rgb, resolution, legend, vehicle, direction, scale=scale)


def write_map_images(
    folder: Path,
    stem: str,
    level: np.ndarray,
    resolution: float,
    x0: float,
    y0: float,
    vehicle_pose: np.ndarray | None = None,  # (4, 4) T^WB, drawn on the colour picture
) -> None:
    """``STEM.png`` (colours, for a person), ``STEM_cost.png`` (map_server), ``STEM.yaml``."""
    _write_png(folder / f"{stem}.png", colour_picture(level, resolution, x0, y0, vehicle_pose))
    _write_png(folder / f"{stem}_cost.png", north_up(cost_image(level)))
    text = map_yaml(f"{stem}_cost.png", resolution, x0, y0, f"{stem}.png")
    atomic_write_text(folder / f"{stem}.yaml", text)


def write_export(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``arrays`` as a compressed ``.npz``, atomically."""
    atomic_write_with(path, lambda tmp: np.savez_compressed(tmp, **arrays))


@dataclass(frozen=True)
class MapExport:
    """One exported map read back."""

    level: np.ndarray  # (nx, ny) uint8
    x0: float  # m
    y0: float  # m
    resolution: float  # m
    frame_id: str
    arrays: dict[str, np.ndarray]  # every key of the file

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x and y of every cell centre, each ``(nx, ny)``."""
        nx, ny = self.level.shape
        x = self.x0 + (np.arange(nx) + 0.5) * self.resolution
        y = self.y0 + (np.arange(ny) + 0.5) * self.resolution
        return np.meshgrid(x, y, indexing="ij")


def load_export(path: str | Path) -> MapExport:
    """A ``P_NNNNNN.npz`` or ``global_map.npz`` of ``terracld stream``."""
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    return MapExport(
        arrays["level"],
        float(arrays["x0"]),
        float(arrays["y0"]),
        float(arrays["resolution"]),
        str(arrays["frame_id"]),
        arrays,
    )

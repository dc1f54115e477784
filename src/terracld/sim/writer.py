"""Output in the RELLIS-3D layout, and the world's own truth beside it; every write atomic.

``OUT/SEQ/os1_cloud_node_kitti_bin/NNNNNN.bin`` (float32 x, y, z, intensity rows),
``OUT/SEQ/os1_cloud_node_semantickitti_label_id/NNNNNN.label`` (uint32, semantic id in the low
16 bits), ``OUT/SEQ/poses.txt`` (KITTI: LiDAR poses relative to the first scan, as the pose
source reports them), ``OUT/SEQ/calib.txt``. Truth, for debugging and known-answer tests:
``OUT/truth/world/*.npy`` + ``world.json`` and ``OUT/truth/SEQ/`` (true poses, route).
Only ``.npy``, text and raw binary files are written, so that a seed gives the same bytes.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from terracld.data.poses import write_poses
from terracld.data.rellis3d import write_frame
from terracld.io import atomic_write_bytes, atomic_write_text
from terracld.sim.route import Route
from terracld.sim.world import World

TRUTH_DIR = "truth"
OBJECT_COLUMNS = (
    "shape",
    "cx",
    "cy",
    "cz",
    "hx",
    "hy",
    "hz",
    "yaw",
    "label",
    "extinction",
    "obstacle",
)


def sequence_name(index: int) -> str:
    return f"{index:05d}"


def frame_name(index: int) -> str:
    return f"{index:06d}"


def write_scan(seq_dir: Path, index: int, points: np.ndarray, labels: np.ndarray) -> None:
    """One scan: ``points: (R, 4)`` float32 and ``labels: (R,)`` uint32 (the reader's writer)."""
    write_frame(seq_dir, index, points, labels)


def write_calib(seq_dir: Path) -> None:
    """KITTI-style calib: no camera here (P0-P3 = [I | 0]); Tr = identity (poses are LiDAR)."""
    eye = "1 0 0 0 0 1 0 0 0 0 1 0"
    lines = [f"P{k}: {eye}" for k in range(4)] + [f"Tr: {eye}"]
    atomic_write_text(seq_dir / "calib.txt", "\n".join(lines) + "\n")


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def write_world_truth(out_dir: Path, world: World, seed: int) -> None:
    """Heightfield, grass, ground and top-down class rasters, objects, grid: ``OUT/truth/world``."""
    folder = out_dir / TRUTH_DIR / "world"
    g, o = world.ground, world.objects
    rasters = {
        "height": g.height.astype(np.float32),
        "grass_height": g.grass.astype(np.float32),
        "ground_classes": g.classes,
        "classes": world.class_raster(),
        "objects": np.c_[o.shape, o.centre, o.half, o.yaw, o.label, o.extinction, o.obstacle],
    }
    for name, array in rasters.items():
        atomic_write_bytes(folder / f"{name}.npy", _npy_bytes(array))
    grid = world.grid
    meta = {
        "style": world.style,
        "seed": seed,
        "grid": {"x0": grid.x0, "y0": grid.y0, "cell": grid.cell, "n": grid.n},
        "raster_layout": "row i at y = y0 + i * cell, column j at x = x0 + j * cell",
        "object_columns": list(OBJECT_COLUMNS),
        "pad_centre": g.pad_centre,
    }
    atomic_write_text(folder / "world.json", json.dumps(meta, indent=2) + "\n")


def write_sequence_truth(
    out_dir: Path,
    seq: str,
    route: Route,
    lidar_world: np.ndarray,
    body_world: np.ndarray,
    reported_relative: np.ndarray,
    true_relative: np.ndarray,
) -> None:
    """True poses (world frame and relative to the first scan) and the route of one sequence."""
    folder = out_dir / TRUTH_DIR / seq
    write_poses(folder / "poses_true.txt", true_relative)
    write_poses(folder / "poses_reported.txt", reported_relative)
    write_poses(folder / "lidar_poses_world.txt", lidar_world)
    write_poses(folder / "body_poses_world.txt", body_world)
    route_rows = np.c_[route.xy, route.yaw, route.speed]  # (F, 4): x, y, yaw, speed
    atomic_write_bytes(folder / "route.npy", _npy_bytes(route_rows))
    atomic_write_bytes(folder / "path.npy", _npy_bytes(route.path))


def write_sequence_poses(seq_dir: Path, relative: np.ndarray) -> None:
    write_poses(seq_dir / "poses.txt", relative)
    write_calib(seq_dir)

"""Label a recorded drive frame by frame: the I/O side of :mod:`terracld.labels.footprint`.

The runner reads the sequence (poses, and the scan at t for the picture's height image) and
hands plain arrays to the pure functions; it never writes files (the CLI does). Given the folder
of ``terracld build-maps``, it labels the grid of each stored F_t and takes the picture's
background from F_t's predicted elevation instead of the scan.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from terracld.data.base import SequenceReader, drive_poses
from terracld.labels.footprint import body_poses, grid_for_pose, positive_mask
from terracld.labels.positive_pictures import max_height_image
from terracld.mapping.features import observed_mask
from terracld.mapping.grid import LocalGrid
from terracld.mapping.store import load_feature_map, map_filename
from terracld.picture import yaw_of

if TYPE_CHECKING:
    from terracld.config import TerraConfig


@dataclass(frozen=True)
class LabelledFrame:
    """The positive cells of one frame on the grid of its F_t."""

    index: int  # frame number
    grid: LocalGrid
    positive: np.ndarray  # (n, n) bool, G_p
    height: np.ndarray | None  # (n, n) m, height relative to the ground at t; NaN where none
    height_source: str  # what ``height`` shows
    ground_xyz: np.ndarray  # (3,) world position of the body origin at t
    yaw: float = 0.0  # rad, the body's world heading at t


def label_kwargs(config: TerraConfig) -> dict[str, Any]:
    """The plain keyword arguments of :func:`label_frames` from a TerraConfig."""
    v = config.vehicle
    return {
        "contacts": np.asarray(v.contact_points()),
        "t_body_lidar": v.body_to_lidar(),
        "cell_size": config.grid.cell_size,
        "n_cells": config.grid.n_cells,
        "past": config.labels.past_frames,
        "future": config.labels.future_frames,
        "after_last_scan": config.labels.after_last_scan,
    }


def label_frames(
    seq: SequenceReader,
    frames: Sequence[int],
    contacts: np.ndarray,  # (4, 2) m, wheel contacts in {B}: lf, rf, lr, rr
    t_body_lidar: np.ndarray,  # (4, 4) T_BL, LiDAR pose in {B} (VehicleConfig.body_to_lidar)
    cell_size: float,  # m
    n_cells: int,
    past: int,
    future: int,
    with_height: bool = True,
    maps_dir: Path | None = None,  # a build-maps folder: label its grids, show its elevation
    after_last_scan: bool = True,  # the path poses.txt records past the last scan labels too
) -> Iterator[LabelledFrame]:
    """G_p of each frame of ``frames``; poses are required (an InputError without)."""
    lidar = seq.require_poses()  # (S, 4, 4)
    poses_wb = body_poses(drive_poses(seq, after_last_scan), t_body_lidar)  # (S [+ A], 4, 4)
    for t in frames:
        ground = poses_wb[t, :3, 3]
        stored = _stored_map(maps_dir, t)
        if stored is not None:
            grid, height, source = stored
        else:
            grid = grid_for_pose(lidar[t], t_body_lidar, cell_size, n_cells)
            height, source = None, "highest point of the scan above the ground (m)"
            if with_height:
                height = max_height_image(seq.frame(t).points_world(), grid, float(ground[2]))
        positive = positive_mask(poses_wb, t, grid, contacts, past, future)
        yield LabelledFrame(t, grid, positive, height, source, ground, yaw_of(poses_wb[t]))


def _stored_map(maps_dir: Path | None, t: int) -> tuple[LocalGrid, np.ndarray, str] | None:
    """The grid of the stored F_t and its elevation (predicted where it has it), or None."""
    if maps_dir is None or not (maps_dir / map_filename(t)).exists():
        return None
    stored = load_feature_map(maps_dir / map_filename(t))
    channels = stored.channels
    name = "mu" if "mu" in channels else "mu_obs"
    height = stored.features[channels.index(name)].astype(np.float64)  # (n, n)
    observed = observed_mask(stored.features)
    if name == "mu":  # predicted cells have a positive predicted variance (fill elsewhere)
        defined = observed | (stored.features[channels.index("var")] > 0)
    else:
        defined = observed
    height[~defined] = np.nan
    return (
        stored.grid,
        height,
        f"F_t {name}: {'predicted' if name == 'mu' else 'mean'} elevation (m)",
    )

"""The one place a scan becomes F_t: the terrain feed.

Every user of the terrain model (``build-maps``, an experiment's frames, ``stream`` and its
learner) fuses a scan and reads F_t through :class:`TerrainFeed`: the scan is fused with its
LiDAR pose (alone, the model reset first, when the recording has no poses: no common world
frame), and F_t is read around the vehicle's ground point under that pose
(:func:`~terracld.mapping.terrain.ground_point`). Batch and stream therefore run the same code.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from terracld.config import TerraConfig
from terracld.mapping.terrain import FeatureMap, TerrainModel, ground_point


def terrain_kwargs(config: TerraConfig) -> dict[str, Any]:
    """The keyword arguments of ``make_terrain_model`` (``mapping/models.py``) from the
    configuration."""
    t, g = config.terrain, config.grid
    return {
        "cell_size": g.cell_size,
        "n_cells": g.n_cells,
        "keep_radius": t.keep_radius,
        "min_range": t.min_range,
        "max_range": t.max_range,
        "scans": t.m_bev_scans,
    }


def frames_to_feed(
    indices: list[int], chosen: list[int], history: int | None, has_poses: bool
) -> list[int]:
    """Frames the model must see, in order, to produce F_t for every chosen t."""
    if not chosen:
        return []
    if not has_poses or history == 0:
        return list(chosen)
    position = {f: k for k, f in enumerate(indices)}
    if history is None:
        return indices[: position[max(chosen)] + 1]
    need: set[int] = set()
    for t in chosen:
        k = position[t]
        need.update(indices[max(0, k - history) : k + 1])
    return sorted(need)


def frame_pose(frame: Any) -> np.ndarray:
    """``(4, 4)`` the LiDAR pose of ``frame``, the identity for a recording without poses."""
    return frame.pose if frame.pose is not None else np.eye(4)


class TerrainFeed:
    """A terrain model fed scan by scan, in the order of the drive."""

    def __init__(
        self,
        model: TerrainModel,
        t_body_lidar: np.ndarray,  # (4, 4) T_BL, the LiDAR's pose in the body frame
        has_poses: bool = True,
    ) -> None:
        self.model = model
        self.t_body_lidar = t_body_lidar
        self.has_poses = has_poses

    @classmethod
    def of(
        cls, config: TerraConfig, has_poses: bool = True, kind: str | None = None
    ) -> TerrainFeed:
        """A fresh model of ``kind`` (default ``terrain.kind``) with the configuration's
        terrain settings and the vehicle's LiDAR mounting."""
        from terracld.mapping.models import make_terrain_model

        model = make_terrain_model(kind or config.terrain.kind, **terrain_kwargs(config))
        return cls(model, config.vehicle.body_to_lidar(), has_poses)

    @property
    def history(self) -> int | None:
        """Scans before t that F_t depends on (None: all of them)."""
        return self.model.history

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(self.model.channels)

    def fuse(self, frame: Any) -> np.ndarray:
        """Add ``frame``'s scan (sensor-frame points) to the model; its LiDAR pose."""
        pose = frame_pose(frame)
        if not self.has_poses:
            self.model.reset()
        self.model.update_sensor(frame.points, pose)
        return pose

    def feature_map(self, pose: np.ndarray) -> FeatureMap:
        """F_t around the vehicle's ground point under the LiDAR pose ``pose: (4, 4)``."""
        return self.model.feature_map(ground_point(pose, self.t_body_lidar))

    def rehearse(self) -> FeatureMap:
        """F_t of :func:`rehearsal_scan` fused into an emptied copy of the model: each kernel a
        scan passes runs once (numba loads its compiled code on a process's first call), so
        that a drive's first scan pays none of it; the model itself is left as it is."""
        scratch = TerrainFeed(copy.deepcopy(self.model), self.t_body_lidar)
        scratch.model.reset()
        pose = np.eye(4)
        scratch.model.update_sensor(rehearsal_scan(self.t_body_lidar), pose)
        return scratch.feature_map(pose)

    def frames(self, sequence: Any, chosen: Sequence[int]) -> Iterator[tuple[int, FeatureMap]]:
        """``(t, F_t)`` of each chosen frame of ``sequence``, in order, each scan F_t needs
        fused before it."""
        feed = frames_to_feed(list(sequence.indices), sorted(chosen), self.history, self.has_poses)
        wanted = set(chosen)
        for frame in sequence.frames(feed):
            pose = self.fuse(frame)
            if frame.index in wanted:
                yield frame.index, self.feature_map(pose)


def rehearsal_scan(t_body_lidar: np.ndarray, half_width: float = 6.0) -> np.ndarray:
    """``(N, 4)`` float32, as a reader gives a scan: a gently rolling ground square of
    ``2 · half_width`` m a side under the LiDAR (mounted as ``t_body_lidar``), 0.25 m apart."""
    axis = np.arange(-half_width, half_width + 1e-9, 0.25)
    x, y = (a.ravel() for a in np.meshgrid(axis, axis))
    z = 0.05 * np.sin(x) * np.cos(y) - t_body_lidar[2, 3]
    return np.stack([x, y, z, np.zeros_like(x)], axis=1).astype(np.float32)

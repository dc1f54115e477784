"""Config -> reader: the one place that reads the data sections of the configuration."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from terracld.config import DataConfig, GroundTruthConfig
from terracld.data.base import DatasetReader, detect_reader, open_dataset
from terracld.data.level import LEVEL_TOLERANCE
from terracld.data.ontology import LEVEL_TABLES, LevelTable, get_ontology
from terracld.data.rosbag import BagOptions
from terracld.errors import ConfigError, InputError

log = logging.getLogger("terracld.data")


def _level_table(reader: str, data: DataConfig, gt: GroundTruthConfig | None) -> LevelTable | None:
    """The configured class lists, each falling back to the reader's default table."""
    if gt is None or all(v is None for v in (gt.traversable, gt.risky, gt.ignored)):
        return None
    default = LEVEL_TABLES.get(data.ontology or reader, LEVEL_TABLES["rellis3d"])
    return LevelTable(
        traversable=tuple(default.traversable if gt.traversable is None else gt.traversable),
        risky=tuple(default.risky if gt.risky is None else gt.risky),
        ignored=tuple(default.ignored if gt.ignored is None else gt.ignored),
    )


def _bag_options(data: DataConfig, body_to_lidar: np.ndarray | None) -> BagOptions:
    ros = data.ros
    return BagOptions(
        scan_topic=ros.scan_topic,
        pose_topic=ros.pose_topic,
        pose_source=ros.pose_source,
        tf_parent=ros.tf_parent,
        tf_child=ros.tf_child,
        pose_frame=ros.pose_frame,
        body_to_lidar=np.eye(4) if body_to_lidar is None else body_to_lidar,
    )


PoseEstimator = Callable[[Any], np.ndarray]
"""``sequence -> (S, 4, 4)`` LiDAR poses of its frames, estimated from its scans."""


def open_from_config(
    root: str | Path,
    data: DataConfig,
    ground_truth: GroundTruthConfig | None = None,
    body_to_lidar: np.ndarray | None = None,
    estimate: PoseEstimator | None = None,
) -> DatasetReader:
    """Open ``root`` with the reader, ontology and level table the configuration names;
    ``body_to_lidar`` (T_BL, from ``VehicleConfig.body_to_lidar()``) turns the body poses of a
    ROS recording into LiDAR poses; ``estimate`` gives the poses of a sequence without its own
    (before the world frame is levelled)."""
    root = Path(root)
    if not root.exists():
        raise InputError(root, "dataset folder not found")
    reader = detect_reader(root) if data.reader == "auto" else data.reader
    options: dict[str, object] = {
        "ontology": get_ontology(data.ontology) if data.ontology else None,
        "levels": _level_table(reader, data, ground_truth),
    }
    if reader == "rosbag":
        options["options"] = _bag_options(data, body_to_lidar)
    dataset = open_dataset(root, reader=reader, **options)
    try:  # an unknown class name in the level table is a configuration error
        dataset.ontology.point_level_lut(dataset.levels)
    except KeyError as exc:
        raise ConfigError(f"ground_truth class lists: {exc.args[0]}") from None
    if estimate is not None:
        dataset = EstimatedPoses(dataset, estimate)  # type: ignore[assignment]
    if data.level_world == "never":
        return dataset
    return LevelledDataset(dataset, data.level_world, LEVEL_TOLERANCE, body_to_lidar)  # type: ignore[return-value]


class _Wrapped:
    """A dataset wrapper: what it does not define, the wrapped dataset ``_inner`` answers."""

    _inner: Any

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):  # not delegated (and no recursion while unpickling)
            raise AttributeError(name)
        return getattr(self._inner, name)


class EstimatedPoses(_Wrapped):
    """The wrapped dataset with the poses of ``estimate`` for each sequence that has none,
    estimated once a sequence; it says so once on stderr."""

    def __init__(self, inner: DatasetReader, estimate: PoseEstimator) -> None:
        self._inner = inner
        self._estimate = estimate
        self._poses: dict[str, np.ndarray] = {}

    def sequence(self, name: str) -> Any:
        seq = self._inner.sequence(name)
        if seq.poses is not None and len(seq.poses):
            return seq
        if name not in self._poses:
            self._poses[name] = self._estimate(seq)
            steps = np.linalg.norm(np.diff(self._poses[name][:, :3, 3], axis=0), axis=1)
            log.warning(
                "%s: no poses of its own: KISS-ICP's, estimated from its %d scans (%.1f m of "
                "path; odometry.poses=kiss-icp)",
                seq.path,
                len(self._poses[name]),
                float(steps.sum()),
            )
        seq.poses = self._poses[name]
        return seq


class LevelledDataset(_Wrapped):
    """The wrapped dataset with its sequences' poses in a level world frame (data/level.py);
    a levelled sequence says so once on stderr, with its tilt."""

    def __init__(
        self,
        inner: DatasetReader,
        mode: str,
        tolerance: float,  # rad
        body_to_lidar: np.ndarray | None,  # (4, 4) T_BL, or None for the identity
    ) -> None:
        self._inner = inner
        self._mode = mode
        self._tolerance = tolerance
        self._body_to_lidar = body_to_lidar

    def sequence(self, name: str) -> Any:
        from terracld.data.level import level_poses

        seq = self._inner.sequence(name)
        if seq.poses is None or len(seq.poses) == 0:
            return seq
        poses, tilt, levelled = level_poses(
            seq.poses, self._body_to_lidar, self._mode, self._tolerance
        )
        if levelled:
            after = getattr(seq, "path_after", None)
            if after is not None:  # the later path turns with the scans' poses
                seq.path_after = poses[0] @ np.linalg.inv(seq.poses[0]) @ after
            seq.poses = poses
            log.warning(
                "%s: the world frame of the poses is tilted %.1f° from the drive's mean up "
                "vector; levelled before fusion (data.level_world=%s, tolerance %.1f°)",
                seq.path,
                math.degrees(tilt),
                self._mode,
                math.degrees(self._tolerance),
            )
        return seq

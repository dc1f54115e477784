"""Config -> reader: the one place that reads the data sections of the configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.config import DataConfig, GroundTruthConfig
from terracld.data.base import DatasetReader, detect_reader, open_dataset
from terracld.data.ontology import LEVEL_TABLES, LevelTable, get_ontology
from terracld.data.rosbag import BagOptions
from terracld.errors import ConfigError, InputError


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
        ros_distro=ros.ros_distro,
    )


def open_from_config(
    root: str | Path,
    data: DataConfig,
    ground_truth: GroundTruthConfig | None = None,
    body_to_lidar: np.ndarray | None = None,
) -> DatasetReader:
    """Open ``root`` with the reader, ontology and level table the configuration names.

    ``body_to_lidar`` (T_BL, from ``VehicleConfig.body_to_lidar()``) turns the body poses of a
    ROS recording into LiDAR poses.
    """
    root = Path(root)
    if not root.exists():
        raise InputError(root, "dataset folder not found")
    reader = detect_reader(root) if data.reader == "auto" else data.reader
    options: dict[str, object] = {
        "keep_padding": data.keep_padding,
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
    return dataset

"""``terracld stream --bag OUT``: the drive as a ROS 2 bag (MCAP storage), written with rosbags.

Topics (frames and conventions in ``docs/stream.md``), every message stamped with its scan's time:

====================== ============================== =========================================
topic                  type                           content
====================== ============================== =========================================
``/terracld/levels``   ``nav_msgs/msg/OccupancyGrid`` levels: traversable 0, risky 50,
                                                      non-traversable 100, unknown −1; frame map
``/terracld/grid_map`` ``grid_map_msgs/msg/GridMap``  layers ``level`` (0, 1, 2), ``class``,
                                                      ``confidence`` (NaN unknown) and every
                                                      channel of F_t as computed; frame map
``/terracld/points``   ``sensor_msgs/msg/PointCloud2`` the scan, x y z intensity float32; frame
                                                      lidar
``/tf``                ``tf2_msgs/msg/TFMessage``     map → base_link (the vehicle), or with
                                                      ``stream.odom_frame`` map → odom
                                                      (identity) and odom → base_link
``/tf_static``         ``tf2_msgs/msg/TFMessage``     base_link → lidar (the mounting), once
====================== ============================== =========================================

The map topics are recorded with the QoS a map publisher offers (reliable, transient local,
depth 1), so that ``ros2 bag play`` serves Nav2's latched subscribers; ``/tf_static`` likewise,
the scan as sensor data (best effort, volatile). ``metadata.yaml`` is written in the layout of
rosbag2 version 5 (QoS profiles as a YAML string), the newest that ROS 2 Humble reads; Iron,
Jazzy and later read it too.

Array layouts. Our maps are indexed ``[i, j]``, i along world x, j along world y, cell (0, 0) at
the corner ``(x0, y0)`` (``mapping/grid.py``). An OccupancyGrid is row-major with rows along y:
``data[j * width + i]``, so ``data = occ.T.ravel()``. A grid_map layer is an Eigen column-major
matrix whose index (0, 0) is the cell of largest x and y (rows run along −x, columns along −y):
``layer[r, c] = ours[n−1−r, n−1−c]`` stored as ``layer.ravel(order="F")``; its pose is the map's
centre. Grids sit at the height of the vehicle's ground point (F_t's heights are relative to it).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from terracld.data.ontology import NO_CLASS, Level
from terracld.errors import InputError
from terracld.mapping.grid import LocalGrid
from terracld.stream.predictor import StreamResult
from terracld.stream.sinks import BASE_FRAME, SENSOR_FRAME, body_pose, translation_quaternion

TOPICS = {
    "levels": ("/terracld/levels", "nav_msgs/msg/OccupancyGrid"),
    "grid_map": ("/terracld/grid_map", "grid_map_msgs/msg/GridMap"),
    "points": ("/terracld/points", "sensor_msgs/msg/PointCloud2"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
}
METADATA_VERSION = 5  # rosbag2's metadata layout of ROS 2 Humble


def qos(latched: bool, reliable: bool = True, depth: int = 1) -> Any:
    """A recorded QoS profile: reliable or best effort; transient local when ``latched``."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    forever = QosTime(sec=2147483647, nsec=4294967295)  # rclcpp's infinite duration
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=forever,
        lifespan=forever,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=forever,
        avoid_ros_namespace_conventions=False,
    )


def topic_qos() -> dict[str, Any]:
    """Topic key -> the QoS profile it is recorded with."""
    return {
        "levels": qos(latched=True),
        "grid_map": qos(latched=True),
        "points": qos(latched=False, reliable=False, depth=5),
        "tf": qos(latched=False, depth=100),
        "tf_static": qos(latched=True),
    }


def humble_metadata(text: str) -> str:
    """rosbags' version 8 ``metadata.yaml`` rewritten in the version 5 layout: the keys of
    versions 6 to 8 (``custom_data``, ``ros_distro``, ``type_description_hash``) dropped."""
    import yaml

    tree = yaml.safe_load(text)
    info = tree["rosbag2_bagfile_information"]
    info["version"] = METADATA_VERSION
    for key in ("custom_data", "ros_distro"):
        info.pop(key, None)
    for topic in info["topics_with_message_count"]:
        topic["topic_metadata"].pop("type_description_hash", None)
    return yaml.safe_dump(tree, sort_keys=False)


OCCUPANCY = {Level.TRAVERSABLE: 0, Level.RISKY: 50, Level.NON_TRAVERSABLE: 100}  # else −1
MAP_LAYERS = ("level", "class", "confidence")  # then the channels of F_t

# grid_map_msgs of grid_map's ROS 2 branches (humble, jazzy, rolling).
GRID_MAP_MSG = """\
std_msgs/Header header
grid_map_msgs/GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
"""
GRID_MAP_INFO_MSG = """\
float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
"""


def typestore() -> Any:
    """ROS 2 Humble's message types plus ``grid_map_msgs`` (no ROS install needed)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = get_types_from_msg(GRID_MAP_INFO_MSG, "grid_map_msgs/msg/GridMapInfo")
    types.update(get_types_from_msg(GRID_MAP_MSG, "grid_map_msgs/msg/GridMap"))
    store.register(types)
    return store


def occupancy(level: np.ndarray) -> np.ndarray:
    """``(n, n)`` int8 occupancy of Level codes: 0, 50, 100, unknown −1."""
    occ = np.full(level.shape, -1, np.int8)
    for value, cost in OCCUPANCY.items():
        occ[level == value] = cost
    return occ


def grid_map_layer(layer: np.ndarray) -> np.ndarray:
    """``(n, n)`` indexed [i, j] (i along x) -> grid_map's column-major float32 ``(n·n,)``."""
    return np.asarray(layer, np.float32)[::-1, ::-1].ravel(order="F")


def from_grid_map_layer(data: np.ndarray, n: int) -> np.ndarray:
    """The inverse of :func:`grid_map_layer`: ``(n, n)`` indexed [i, j]."""
    return np.asarray(data, np.float32).reshape(n, n, order="F")[::-1, ::-1]


def map_layers(result: StreamResult) -> dict[str, np.ndarray]:
    """The GridMap's layers, ``(n, n)`` float32 each: level, class, confidence, F_t's channels."""
    unknown = result.level == Level.UNKNOWN
    layers = {
        "level": np.where(unknown, np.nan, result.level).astype(np.float32),
        "class": np.where(result.cls == NO_CLASS, np.nan, result.cls).astype(np.float32),
        "confidence": np.where(unknown, np.nan, result.confidence).astype(np.float32),
    }
    if result.fmap is not None:
        for name, layer in zip(result.fmap.channels, result.fmap.features, strict=True):
            layers[name] = layer.astype(np.float32)
    return layers


class RosMessages:
    """Builds the bag's messages from a stream frame (pure: arrays in, message objects out)."""

    def __init__(
        self,
        store: Any,
        t_body_lidar: np.ndarray,  # (4, 4) T_BL
        map_frame: str = "map",
        base_frame: str = BASE_FRAME,
        sensor_frame: str = SENSOR_FRAME,
        odom_frame: str | None = None,
    ) -> None:
        self.t = store.types
        self.t_body_lidar = t_body_lidar
        self.map_frame, self.base_frame, self.sensor_frame = map_frame, base_frame, sensor_frame
        self.odom_frame = odom_frame

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def pose(self, xyz: np.ndarray, quat: np.ndarray | None = None) -> Any:
        q = np.array([0.0, 0.0, 0.0, 1.0]) if quat is None else quat
        return self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](*map(float, xyz)),
            orientation=self.t["geometry_msgs/msg/Quaternion"](*map(float, q)),
        )

    def occupancy_grid(self, level: np.ndarray, grid: LocalGrid, z: float, stamp_ns: int) -> Any:
        header = self.header(stamp_ns, self.map_frame)
        info = self.t["nav_msgs/msg/MapMetaData"](
            map_load_time=header.stamp,
            resolution=float(grid.cell_size),
            width=grid.n,  # along x
            height=grid.n,  # along y
            origin=self.pose(np.array([grid.x0, grid.y0, z])),
        )
        data = occupancy(level).T.ravel()  # (n·n,) row-major, rows along y
        return self.t["nav_msgs/msg/OccupancyGrid"](header=header, info=info, data=data)

    def grid_map(
        self, layers: dict[str, np.ndarray], grid: LocalGrid, z: float, stamp_ns: int
    ) -> Any:
        t = self.t
        side = grid.n * grid.cell_size
        centre = np.array([grid.x0 + side / 2, grid.y0 + side / 2, z])
        info = t["grid_map_msgs/msg/GridMapInfo"](
            resolution=float(grid.cell_size), length_x=side, length_y=side, pose=self.pose(centre)
        )
        dim = t["std_msgs/msg/MultiArrayDimension"]
        layout = t["std_msgs/msg/MultiArrayLayout"](
            dim=[dim("column_index", grid.n, grid.n * grid.n), dim("row_index", grid.n, grid.n)],
            data_offset=0,
        )
        data = [
            t["std_msgs/msg/Float32MultiArray"](layout=layout, data=grid_map_layer(layer))
            for layer in layers.values()
        ]
        return t["grid_map_msgs/msg/GridMap"](
            header=self.header(stamp_ns, self.map_frame),
            info=info,
            layers=list(layers),
            basic_layers=["level"],
            data=data,
            outer_start_index=0,
            inner_start_index=0,
        )

    def point_cloud(self, points: np.ndarray, stamp_ns: int) -> Any:
        field = self.t["sensor_msgs/msg/PointField"]
        fields = [field(name, 4 * k, field.FLOAT32, 1) for k, name in enumerate("xyz")]
        fields.append(field("intensity", 12, field.FLOAT32, 1))
        xyzi = np.ascontiguousarray(points[:, :4], dtype="<f4")  # (N, 4)
        return self.t["sensor_msgs/msg/PointCloud2"](
            header=self.header(stamp_ns, self.sensor_frame),
            height=1,
            width=len(xyzi),
            fields=fields,
            is_bigendian=False,
            point_step=16,
            row_step=16 * len(xyzi),
            data=xyzi.view(np.uint8).ravel(),
            is_dense=True,
        )

    def transform(self, pose: np.ndarray, parent: str, child: str, stamp_ns: int) -> Any:
        t = self.t
        xyz, q = translation_quaternion(pose)
        return t["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, parent),
            child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](*map(float, xyz)),
                rotation=t["geometry_msgs/msg/Quaternion"](*map(float, q)),
            ),
        )

    def tf(self, lidar_pose: np.ndarray, stamp_ns: int) -> Any:
        """map → base_link, or map → odom (identity) and odom → base_link."""
        body = body_pose(lidar_pose, self.t_body_lidar)
        if self.odom_frame is None:
            chain = [self.transform(body, self.map_frame, self.base_frame, stamp_ns)]
        else:
            chain = [
                self.transform(np.eye(4), self.map_frame, self.odom_frame, stamp_ns),
                self.transform(body, self.odom_frame, self.base_frame, stamp_ns),
            ]
        return self.t["tf2_msgs/msg/TFMessage"](transforms=chain)

    def tf_static(self, stamp_ns: int) -> Any:
        """base_link → lidar, the LiDAR's mounting."""
        mount = self.transform(self.t_body_lidar, self.base_frame, self.sensor_frame, stamp_ns)
        return self.t["tf2_msgs/msg/TFMessage"](transforms=[mount])

    def frame(self, result: StreamResult, points: np.ndarray, stamp_ns: int) -> dict[str, Any]:
        """Topic key -> message (``/tf_static`` not among them), every one stamped ``stamp_ns``."""
        z = result.fmap.z_ground if result.fmap is not None else float(result.pose[2, 3])
        return {
            "levels": self.occupancy_grid(result.level, result.grid, z, stamp_ns),
            "grid_map": self.grid_map(map_layers(result), result.grid, z, stamp_ns),
            "points": self.point_cloud(points, stamp_ns),
            "tf": self.tf(result.pose, stamp_ns),
        }


def check_bag_target(path: Path, replace: bool = False) -> None:
    """Refuse an ``--bag`` path that exists and is not a ROS 2 bag, or is one and ``replace``
    is not given."""
    if not path.exists():
        return
    if not (path.is_dir() and (path / "metadata.yaml").is_file()):
        raise InputError(path, "exists and is not a ROS 2 bag folder; give a new path")
    if not replace:
        raise InputError(path, "a ROS 2 bag is already here; --replace overwrites it")


class BagSink:
    """A stream sink writing a ROS 2 bag folder (MCAP storage) at ``path``, atomically.

    The bag is written as ``.NAME.partial/NAME`` beside ``path`` and moved to ``path`` on a
    clean exit; otherwise ``path`` stays as it was.
    """

    def __init__(self, path: Path, t_body_lidar: np.ndarray, frames: dict[str, str]) -> None:
        check_bag_target(path, replace=True)
        self.path = path
        self.partial = path.with_name(f".{path.name}.partial")  # holds the bag being written
        self.store = typestore()
        self.messages = RosMessages(self.store, t_body_lidar, **frames)
        self.writer: Any = None
        self.connections: dict[str, Any] = {}
        self.static_written = False

    def __enter__(self) -> BagSink:
        from rosbags.rosbag2 import StoragePlugin, Writer

        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            shutil.rmtree(self.partial, ignore_errors=True)  # of an earlier killed run
            self.partial.mkdir()
            self.writer = Writer(
                self.partial / self.path.name, version=8, storage_plugin=StoragePlugin.MCAP
            )
            self.writer.open()
        except OSError as error:
            raise InputError(self.path, f"cannot write the bag: {error.strerror}") from None
        profiles = topic_qos()
        for key, (topic, msgtype) in TOPICS.items():
            self.connections[key] = self.writer.add_connection(
                topic, msgtype, typestore=self.store, offered_qos_profiles=[profiles[key]]
            )
        return self

    def add(self, result: StreamResult, points: np.ndarray, stamp_ns: int) -> None:
        messages = self.messages.frame(result, points, stamp_ns)
        if not self.static_written:
            messages["tf_static"] = self.messages.tf_static(stamp_ns)
            self.static_written = True
        for key, msg in messages.items():
            msgtype = TOPICS[key][1]
            data = self.store.serialize_cdr(msg, msgtype)
            self.writer.write(self.connections[key], stamp_ns, data)

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        if self.writer is None:
            return
        self.writer.close()
        if kind is not None:
            shutil.rmtree(self.partial, ignore_errors=True)
            return
        metadata = self.partial / self.path.name / "metadata.yaml"
        metadata.write_text(humble_metadata(metadata.read_text()))
        if self.path.exists():
            shutil.rmtree(self.path)
        (self.partial / self.path.name).rename(self.path)
        self.partial.rmdir()

"""A robot's own recordings: ROS 1 bags, ROS 2 bags (sqlite3 or MCAP storage) and MCAP files.

Read with the pure-Python ``rosbags`` library (no ROS installation needed).

- Scans: ``sensor_msgs/PointCloud2`` on ``scan_topic`` (default: the bag's only PointCloud2
  topic). Fields ``x, y, z`` (float32 or float64) and, when present, ``intensity``; points are in
  the message's frame, taken to be the LiDAR's. NaN rows of organised clouds are no-return rows
  and are counted as padding, like the (0, 0, 0) rows of RELLIS-3D.
- Poses: ``nav_msgs/Odometry`` on ``pose_topic`` (default: the only Odometry topic) or the
  transforms ``tf_parent → tf_child`` on ``/tf``; either gives the pose of the vehicle body
  (``pose_frame="body"``, then the LiDAR pose is ``T_WB · T_BL`` with the LiDAR mounting of the
  vehicle configuration) or of the LiDAR itself (``pose_frame="lidar"``). Poses are interpolated
  to each scan's time (linear in translation, spherical in rotation); a scan outside the span of
  the pose messages has no pose and is an error when poses are needed.
- Frames are numbered 0, 1, … in the order of the scan messages' timestamps.

A path that is a ``.bag`` file, an ``.mcap`` file or a ROS 2 bag folder (``metadata.yaml``) is
one sequence, named after it; a folder of such recordings has one sequence each.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from terracld.data.base import NamedSequences, chosen_frames, is_recording, register_reader
from terracld.data.frame import Frame
from terracld.errors import InputError, TerraError

log = logging.getLogger("terracld.data")

POINTCLOUD2 = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
ODOMETRY = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")
TF = ("tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage")
# message definitions for a bag that carries none: these three read the same in every distribution
TYPESTORE = "ros2_humble"


def _bag_errors() -> tuple[type[BaseException], ...]:
    """What rosbags raises on a recording whose bytes are damaged: its own reader, deserialiser
    and storage errors, and the struct / index / size / decompression errors of its parsers."""
    import struct
    import zlib

    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Ros1ReaderError
    from rosbags.rosbag2 import ReaderError as Ros2ReaderError
    from rosbags.serde import SerdeError

    return (
        AnyReaderError,
        Ros1ReaderError,
        Ros2ReaderError,
        SerdeError,
        struct.error,
        zlib.error,
        EOFError,
        IndexError,
        KeyError,
        OverflowError,
        ValueError,  # UnicodeDecodeError and lz4 / zstd frame errors among them
        OSError,
    )


@contextmanager
def reading(path: Path, what: str) -> Iterator[None]:
    """Turn the errors of a damaged recording into one InputError naming ``path``."""
    try:
        yield
    except TerraError:
        raise
    except _bag_errors() as exc:
        raise InputError(path, f"damaged recording: cannot read {what} ({exc})") from None


# sensor_msgs/PointField datatypes -> numpy
_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def cloud_to_points(msg: Any, source: Path) -> tuple[np.ndarray, int]:
    """A PointCloud2 message -> ``(N, 4)`` float32 x, y, z, intensity and its NaN-row count."""
    names = {f.name: f for f in msg.fields}
    missing = [n for n in "xyz" if n not in names]
    if missing:
        raise InputError(source, f"PointCloud2 has no field {missing[0]!r}")
    order = ">" if msg.is_bigendian else "<"
    wanted = [n for n in ("x", "y", "z", "intensity") if n in names]
    for n in wanted:
        if names[n].datatype not in _FIELD_TYPES:
            raise InputError(source, f"PointCloud2 field {n!r} has datatype {names[n].datatype}")
    dtype = np.dtype(
        {
            "names": wanted,
            "formats": [order + _FIELD_TYPES[names[n].datatype] for n in wanted],
            "offsets": [names[n].offset for n in wanted],
            "itemsize": msg.point_step,
        }
    )
    n_points = msg.width * msg.height
    data = np.asarray(msg.data, dtype=np.uint8)
    if msg.row_step * msg.height != len(data) or msg.point_step * msg.width > msg.row_step:
        raise InputError(source, "PointCloud2 data is shorter than its width × height")
    rows = data.reshape(msg.height, msg.row_step)[:, : msg.point_step * msg.width]  # (H, W·step)
    cloud = np.ascontiguousarray(rows).view(dtype).reshape(n_points)  # (N,) structured
    out = np.zeros((n_points, 4), np.float32)
    for c, n in enumerate(wanted):
        out[:, c] = cloud[n]
    nan = ~np.isfinite(out[:, :3]).all(axis=1)
    out[nan] = 0.0  # no-return rows, as RELLIS-3D writes them
    return out, int(nan.sum())


def _pose_matrix(position: Any, orientation: Any) -> np.ndarray:
    """The pose ``(4, 4)``; all NaN when a value is not finite."""
    quat = [orientation.x, orientation.y, orientation.z, orientation.w]
    if not np.all(np.isfinite([*quat, position.x, position.y, position.z])):
        return np.full((4, 4), np.nan)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(quat).as_matrix()
    pose[:3, 3] = [position.x, position.y, position.z]
    return pose


def interpolate_poses(
    times: np.ndarray, poses: np.ndarray, query: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(Q, 4, 4)`` at ``query`` times from samples ``(S,)``, ``(S, 4, 4)``; and each
    query's distance in time outside the samples' span (0 inside; those get the nearest
    sample)."""
    order = np.argsort(times, kind="stable")
    times, poses = times[order], poses[order]
    keep = np.concatenate([[True], np.diff(times) > 0])  # drop duplicate stamps
    times, poses = times[keep], poses[keep]
    gap = np.maximum(np.maximum(times[0] - query, query - times[-1]), 0.0)
    if len(times) == 1:
        return np.repeat(poses, len(query), axis=0), gap
    q = np.clip(query, times[0], times[-1])
    out = np.tile(np.eye(4), (len(query), 1, 1))
    out[:, :3, :3] = Slerp(times, Rotation.from_matrix(poses[:, :3, :3]))(q).as_matrix()
    for axis in range(3):
        out[:, axis, 3] = np.interp(q, times, poses[:, axis, 3])
    return out, gap


# Seconds a scan may lie outside the pose messages' span and take the nearest pose (with a
# warning beyond one pose interval): at 2 m/s, 1 m of motion the poses do not show.
POSE_GAP_LIMIT_S = 0.5


@dataclass
class BagSequence:
    """The scans of one recording, read one message at a time."""

    name: str
    path: Path
    scan_topic: str
    indices: list[int]
    stamps: np.ndarray  # (S,) int64 ns, scan message timestamps in frame order
    poses: np.ndarray | None  # (S, 4, 4) LiDAR -> world at each scan
    pose_ok: np.ndarray | None  # (S,) bool, scan within POSE_GAP_LIMIT_S of the pose span
    typestore: Any
    keep_padding: bool = False
    pose_gap: np.ndarray | None = None  # (S,) s, time outside the span of the pose messages

    @property
    def has_labels(self) -> bool:
        return False

    def require_poses(self, indices: Sequence[int] | None = None) -> np.ndarray:
        """The poses; an InputError when there are none or a scan of ``indices`` (all when
        None) lies beyond ``POSE_GAP_LIMIT_S`` outside their span."""
        if self.poses is None:
            raise InputError(self.path, "has no pose messages: this needs poses")
        ok = self.pose_ok if indices is None else self.pose_ok[list(indices)]
        if not ok.all():
            chosen = self.indices if indices is None else list(indices)
            self._refuse(int(chosen[int(np.flatnonzero(~ok)[0])]))
        return self.poses

    def _refuse(self, index: int) -> None:
        gap = "" if self.pose_gap is None else f" by {self.pose_gap[index]:.2f} s"
        raise InputError(
            self.path,
            f"scan {index} lies outside the pose messages' time span{gap} "
            f"(a scan may lie up to {POSE_GAP_LIMIT_S} s outside it)",
        )

    def __len__(self) -> int:
        return len(self.indices)

    def frame(self, index: int, keep_padding: bool | None = None) -> Frame:
        return next(self.frames([index], keep_padding))

    def frames(
        self, selection: str | Sequence[int] | None = None, keep_padding: bool | None = None
    ) -> Iterator[Frame]:
        """Frames in order; one pass over the recording for the whole selection."""
        from rosbags.highlevel import AnyReader

        chosen = chosen_frames(selection, self.indices)
        if selection is not None and not isinstance(selection, str):
            bad = [i for i in chosen if not 0 <= i < len(self.indices)]
            if bad:
                raise TerraError(f"recording {self.path} has no frame {bad[0]}")
        wanted = set(chosen)
        keep = self.keep_padding if keep_padding is None else keep_padding
        frames: dict[int, Frame] = {}
        with reading(self.path, "the scans"):
            reader_cm = AnyReader([self.path], default_typestore=self.typestore)
            reader = reader_cm.__enter__()
        try:
            conns = [c for c in reader.connections if c.topic == self.scan_topic]
            by_stamp = {int(t): i for i, t in enumerate(self.stamps)}
            messages = reader.messages(connections=conns)
            while True:
                with reading(self.path, f"a scan on {self.scan_topic}"):
                    item = next(messages, None)
                    if item is None:
                        break
                    conn, stamp, raw = item
                    index = by_stamp.get(int(stamp))
                    if index is None or index not in wanted:
                        continue
                    frames[index] = self._frame(index, reader.deserialize(raw, conn.msgtype), keep)
                # Yield in selection order as soon as the next one is ready.
                while chosen and chosen[0] in frames:
                    yield frames.pop(chosen.pop(0))
        finally:
            reader_cm.__exit__(None, None, None)
        if chosen:
            raise InputError(self.path, f"scan {chosen[0]} could not be read back")

    def _frame(self, index: int, msg: Any, keep_padding: bool) -> Frame:
        points, _ = cloud_to_points(msg, self.path)
        padding = ~(points[:, :3] != 0).any(axis=1)
        rows = points if keep_padding else points[~padding]
        pose = None
        if self.poses is not None:
            if not self.pose_ok[index]:
                self._refuse(index)
            pose = self.poses[index]
        return Frame(
            index,
            np.ascontiguousarray(rows),
            None,
            pose,
            self.path,
            n_raw=len(points),
            n_padding=int(padding.sum()),
            n_nonfinite=0,
        )


@dataclass(frozen=True)
class BagOptions:
    scan_topic: str | None = None
    pose_topic: str | None = None
    pose_source: str = "odometry"  # odometry | tf
    tf_parent: str = "odom"
    tf_child: str = "base_link"
    pose_frame: str = "body"  # body | lidar: which frame the pose messages give
    body_to_lidar: np.ndarray = field(default_factory=lambda: np.eye(4))  # T_BL (4, 4)


def _pick(
    path: Path, topics: dict[str, str], types: tuple[str, ...], want: str | None, what: str
) -> str:
    if want is not None:
        if want not in topics:
            raise InputError(path, f"has no topic {want!r} (topics: {', '.join(sorted(topics))})")
        if topics[want] not in types:
            raise InputError(path, f"topic {want!r} is {topics[want]}, not a {what}")
        return want
    found = sorted(t for t, kind in topics.items() if kind in types)
    if len(found) != 1:
        listing = ", ".join(found) if found else "none"
        raise InputError(path, f"cannot choose the {what} topic ({listing}): set it in the config")
    return found[0]


def open_bag_sequence(path: Path, options: BagOptions, keep_padding: bool = False) -> BagSequence:
    """Index a recording: scan timestamps, and every pose message interpolated to them."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores(TYPESTORE))
    try:
        reader_cm = AnyReader([path], default_typestore=typestore)
        reader = reader_cm.__enter__()
    except Exception as exc:  # rosbags raises its own error types for unreadable files
        raise InputError(path, f"not a readable ROS bag or MCAP file ({exc})") from None
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        scan_topic = _pick(path, topics, POINTCLOUD2, options.scan_topic, "PointCloud2")
        scan_conns = [c for c in reader.connections if c.topic == scan_topic]
        with reading(path, f"the messages of {scan_topic}"):
            stamps = [t for _, t, _ in reader.messages(connections=scan_conns)]
        stamps = np.array(stamps, np.int64)
        if len(stamps) == 0:
            raise InputError(path, f"topic {scan_topic} has no messages: empty sequence")
        stamps.sort()
        if np.any(np.diff(stamps) == 0):
            raise InputError(path, f"two scans on {scan_topic} share a timestamp")
        with reading(path, "the pose messages"):
            times, samples = _pose_samples(reader, path, topics, options)
    finally:
        reader_cm.__exit__(None, None, None)
    poses = pose_ok = gap = None
    if len(times):
        body, gap_ns = interpolate_poses(times.astype(np.float64), samples, stamps.astype(float))
        poses = body @ options.body_to_lidar if options.pose_frame == "body" else body
        gap = gap_ns / 1e9
        pose_ok = gap <= POSE_GAP_LIMIT_S
        interval = float(np.median(np.diff(np.unique(times)))) / 1e9 if len(times) > 1 else 0.0
        late = pose_ok & (gap > interval)
        if late.any():
            log.warning(
                "%s: %d scan(s) lie up to %.2f s outside the pose messages' time span (more "
                "than one pose interval, %.3f s); they take the nearest pose",
                path,
                int(late.sum()),
                float(gap[late].max()),
                interval,
            )
    name = path.stem if path.is_file() else path.name
    return BagSequence(
        name,
        path,
        scan_topic,
        list(range(len(stamps))),
        stamps,
        poses,
        pose_ok,
        typestore,
        keep_padding,
        gap,
    )


def _pose_samples(
    reader: Any, path: Path, topics: dict[str, str], options: BagOptions
) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps ``(P,)`` ns and poses ``(P, 4, 4)`` of the pose source (may be empty)."""
    times: list[int] = []
    poses: list[np.ndarray] = []
    if options.pose_source == "odometry":
        odometry = [t for t, kind in topics.items() if kind in ODOMETRY]
        if options.pose_topic is None and not odometry:
            return np.zeros(0, np.int64), np.zeros((0, 4, 4))
        topic = _pick(path, topics, ODOMETRY, options.pose_topic, "Odometry")
        conns = [c for c in reader.connections if c.topic == topic]
        for i, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp
            times.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
            poses.append(_pose_matrix(msg.pose.pose.position, msg.pose.pose.orientation))
            _require_finite(path, f"{topic}: message {i}", poses[-1])
    elif options.pose_source == "tf":
        conns = [c for c in reader.connections if c.msgtype in TF and c.topic == "/tf"]
        for conn, _, raw in reader.messages(connections=conns):
            for tr in reader.deserialize(raw, conn.msgtype).transforms:
                if tr.header.frame_id.lstrip("/") == options.tf_parent and (
                    tr.child_frame_id.lstrip("/") == options.tf_child
                ):
                    stamp = tr.header.stamp
                    times.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
                    poses.append(_pose_matrix(tr.transform.translation, tr.transform.rotation))
                    pair = f"{options.tf_parent} -> {options.tf_child}"
                    _require_finite(path, f"/tf: {pair} message {len(poses) - 1}", poses[-1])
        if not times:
            raise InputError(path, f"no /tf transform {options.tf_parent} -> {options.tf_child}")
    else:
        raise TerraError(f"unknown pose source {options.pose_source!r} (odometry or tf)")
    return np.asarray(times, np.int64), np.asarray(poses).reshape(-1, 4, 4)


def _require_finite(path: Path, where: str, pose: np.ndarray) -> None:
    if not np.all(np.isfinite(pose)):
        raise InputError(path, f"{where} holds a pose that is not finite (NaN or inf)")


class BagDataset(NamedSequences):
    """One recording, or a folder of recordings, as a dataset of sequences."""

    layout = "rellis3d"
    kind = "recording"

    def __init__(self, root: Path, options: BagOptions | None = None, **dataset: Any) -> None:
        self.options = options or BagOptions()
        super().__init__(root, **dataset)

    def find_sequences(self, root: Path) -> dict[str, Path]:
        if is_recording(root):
            return {root.stem if root.is_file() else root.name: root}
        paths = {
            (p.stem if p.is_file() else p.name): p
            for p in sorted(root.iterdir())
            if is_recording(p)
        }
        if not paths:
            raise InputError(root, "no ROS bag, ROS 2 bag folder or MCAP file here")
        return paths

    def sequence(self, name: str) -> BagSequence:
        return open_bag_sequence(self.sequence_path(name), self.options, self.keep_padding)


@register_reader("rosbag")
def open_rosbag(root: Path, **options: Any) -> BagDataset:
    return BagDataset(root, **options)

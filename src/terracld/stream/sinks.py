"""Where a stream's maps go besides its ``.npz`` export: a ROS 2 bag, a Foxglove server, MCAP.

``session.run_stream`` calls :meth:`StreamSink.add` with every streamed frame, its scan and
its time, after the frame's export; each sink is a context manager.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from terracld.stream.predictor import StreamResult

# REP 105 names under stream.map_frame on the outputs' /tf, which carries its own transforms
BASE_FRAME = "base_link"  # the vehicle's body {B}
SENSOR_FRAME = "lidar"  # the LiDAR, child of BASE_FRAME by the mounting T_BL


class StreamSink(Protocol):
    """One more output of ``terracld stream``."""

    def add(self, result: StreamResult, points: np.ndarray, stamp_ns: int) -> None:
        """Write one frame: its map, its scan ``points: (N, 4)`` (sensor frame), its time."""
        ...


def frame_stamps_ns(sequence: Any, rate: float) -> dict[int, int]:
    """Frame number -> scan time (ns): a recording's message stamps or KITTI's ``times.txt``,
    else ``frame / rate`` (stamped at ``rate`` Hz from t = 0)."""
    stamps = getattr(sequence, "stamps", None)
    if stamps is not None:
        return {int(i): int(t) for i, t in zip(sequence.indices, stamps, strict=True)}
    return {int(i): round(int(i) * 1e9 / rate) for i in sequence.indices}


def body_pose(lidar_pose: np.ndarray, t_body_lidar: np.ndarray) -> np.ndarray:
    """T_WB ``(4, 4)``, the vehicle's body in the world, from the LiDAR's pose T_WL and T_BL."""
    return lidar_pose @ np.linalg.inv(t_body_lidar)


def translation_quaternion(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(3,)`` translation and ``(4,)`` unit quaternion (x, y, z, w) of a rigid ``(4, 4)``."""
    from scipy.spatial.transform import Rotation

    return pose[:3, 3].copy(), Rotation.from_matrix(pose[:3, :3]).as_quat()

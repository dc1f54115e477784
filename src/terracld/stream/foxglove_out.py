"""``terracld stream --foxglove / --foxglove-mcap``: the drive live in Foxglove, or as MCAP.

With the Foxglove SDK (``foxglove-sdk``): a WebSocket server on 127.0.0.1 (subprotocol
``foxglove.sdk.v1``; open ``ws://localhost:PORT`` in Foxglove) and/or an MCAP writer, both
sinks of one SDK context, so they carry the same channels (protobuf-encoded Foxglove schemas),
every message stamped (and logged at) its scan's time:

========================= ================= ==============================================
topic                     schema            content
========================= ================= ==============================================
``/terracld/levels``      ``Grid``          float32 fields ``level`` (0, 1, 2), ``class``,
                                            ``confidence``; NaN unknown; frame map
``/terracld/points``      ``PointCloud``    the scan, x y z intensity float32; frame lidar
``/tf``                   ``FrameTransform`` map → base_link, base_link → lidar
``/terracld/vehicle``     ``SceneUpdate``   a box of the vehicle's footprint in base_link
========================= ================= ==============================================

A Grid's cells are row-major with rows along the pose's y and columns along x, its pose the
corner of cell (0, 0): for our ``[i, j]`` maps (i along x) the cell of row j, column i is
``[i, j]``, so ``data = stack(layers).transpose(2, 1, 0)`` (rows j, columns i, fields).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np

from terracld.errors import InputError, TerraError
from terracld.stream.predictor import StreamResult
from terracld.stream.rosbag_out import map_layers
from terracld.stream.sinks import BASE_FRAME, SENSOR_FRAME, body_pose, translation_quaternion

TOPICS = {
    "levels": "/terracld/levels",
    "points": "/terracld/points",
    "tf": "/tf",
    "vehicle": "/terracld/vehicle",
}
GRID_FIELDS = ("level", "class", "confidence")  # float32 each, in this order
VEHICLE_RGBA = (0.15, 0.35, 0.9, 0.6)


def grid_cells(layers: dict[str, np.ndarray]) -> np.ndarray:
    """``(n_y, n_x, F)`` float32 cells of a Foxglove Grid from ``(n, n)`` layers indexed [i, j]."""
    return np.stack([layers[name] for name in GRID_FIELDS]).transpose(2, 1, 0).astype("<f4")


class FoxgloveMessages:
    """Builds the Foxglove messages of a stream frame (pure: arrays in, messages out)."""

    def __init__(
        self,
        t_body_lidar: np.ndarray,  # (4, 4) T_BL
        footprint: tuple[float, float, float],  # m, length, width, height of the vehicle box
        map_frame: str = "map",
        base_frame: str = BASE_FRAME,
        sensor_frame: str = SENSOR_FRAME,
    ) -> None:
        self.t_body_lidar = t_body_lidar
        self.footprint = footprint
        self.map_frame, self.base_frame, self.sensor_frame = map_frame, base_frame, sensor_frame

    @staticmethod
    def timestamp(stamp_ns: int) -> Any:
        from foxglove.messages import Timestamp

        return Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)

    @staticmethod
    def pose(xyz: np.ndarray, quat: np.ndarray | None = None) -> Any:
        from foxglove.messages import Pose, Quaternion, Vector3

        q = np.array([0.0, 0.0, 0.0, 1.0]) if quat is None else quat
        x, y, z = map(float, xyz)
        qx, qy, qz, qw = map(float, q)
        return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))

    @staticmethod
    def fields(names: tuple[str, ...]) -> list[Any]:
        from foxglove.messages import PackedElementField, PackedElementFieldNumericType

        f32 = PackedElementFieldNumericType.Float32
        return [PackedElementField(name=n, offset=4 * k, type=f32) for k, n in enumerate(names)]

    def grid(self, result: StreamResult, z: float, stamp_ns: int) -> Any:
        from foxglove.messages import Grid, Vector2

        g = result.grid
        cells = grid_cells(map_layers(result))  # (n_y, n_x, 3)
        return Grid(
            timestamp=self.timestamp(stamp_ns),
            frame_id=self.map_frame,
            pose=self.pose(np.array([g.x0, g.y0, z])),
            column_count=g.n,
            cell_size=Vector2(x=float(g.cell_size), y=float(g.cell_size)),
            row_stride=4 * len(GRID_FIELDS) * g.n,
            cell_stride=4 * len(GRID_FIELDS),
            fields=self.fields(GRID_FIELDS),
            data=cells.tobytes(),
        )

    def point_cloud(self, points: np.ndarray, stamp_ns: int) -> Any:
        from foxglove.messages import PointCloud

        xyzi = np.ascontiguousarray(points[:, :4], dtype="<f4")  # (N, 4)
        return PointCloud(
            timestamp=self.timestamp(stamp_ns),
            frame_id=self.sensor_frame,
            pose=self.pose(np.zeros(3)),
            point_stride=16,
            fields=self.fields(("x", "y", "z", "intensity")),
            data=xyzi.tobytes(),
        )

    def transforms(self, lidar_pose: np.ndarray, stamp_ns: int) -> list[Any]:
        from foxglove.messages import FrameTransform, Quaternion, Vector3

        out = []
        body = body_pose(lidar_pose, self.t_body_lidar)
        for pose, parent, child in (
            (body, self.map_frame, self.base_frame),
            (self.t_body_lidar, self.base_frame, self.sensor_frame),
        ):
            xyz, q = translation_quaternion(pose)
            out.append(
                FrameTransform(
                    timestamp=self.timestamp(stamp_ns),
                    parent_frame_id=parent,
                    child_frame_id=child,
                    translation=Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                    rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
                )
            )
        return out

    def vehicle(self, stamp_ns: int) -> Any:
        from foxglove.messages import Color, CubePrimitive, SceneEntity, SceneUpdate, Vector3

        length, width, height = self.footprint
        r, g, b, a = VEHICLE_RGBA
        cube = CubePrimitive(
            pose=self.pose(np.array([0.0, 0.0, height / 2])),
            size=Vector3(x=length, y=width, z=height),
            color=Color(r=r, g=g, b=b, a=a),
        )
        entity = SceneEntity(
            timestamp=self.timestamp(stamp_ns),
            frame_id=self.base_frame,
            id="vehicle",
            frame_locked=True,
            cubes=[cube],
        )
        return SceneUpdate(entities=[entity])


def _subscribe_watch() -> Any:
    """A server listener (every callback of the SDK's ``ServerListener``, so a client leaving
    finds ``on_unsubscribe``) that notes when a client subscribes to the levels channel."""
    from foxglove import ServerListener

    class SubscribeWatch(ServerListener):
        def __init__(self) -> None:
            self.subscribed = threading.Event()

        def on_subscribe(self, client: Any, channel: Any) -> None:
            if channel.topic == TOPICS["levels"]:
                self.subscribed.set()

    return SubscribeWatch()


class FoxgloveSink:
    """A stream sink logging to a Foxglove WebSocket server and/or an MCAP file. ``port``: serve
    on 127.0.0.1:port (0: any free port; None: no server); ``mcap``: also write these channels to
    that file (replaced if it exists, atomically at the end)."""

    def __init__(
        self,
        messages: FoxgloveMessages,
        port: int | None = None,
        mcap: Path | None = None,
    ) -> None:
        self.messages = messages
        self.port_wanted = port
        self.mcap = mcap
        self.server: Any = None
        self.writer: Any = None
        self.watch = _subscribe_watch()

    @property
    def port(self) -> int:
        """The server's port (after ``__enter__``)."""
        return int(self.server.port)

    def __enter__(self) -> FoxgloveSink:
        import foxglove
        from foxglove.channels import (
            FrameTransformChannel,
            GridChannel,
            PointCloudChannel,
            SceneUpdateChannel,
        )

        self.context = foxglove.Context()
        if self.mcap is not None:
            try:
                self.mcap.parent.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise InputError(
                    self.mcap, f"cannot write the MCAP file: {error.strerror}"
                ) from None
            self.partial = self.mcap.with_name(f".{self.mcap.name}.partial")
            try:
                self.writer = foxglove.open_mcap(
                    self.partial, allow_overwrite=True, context=self.context
                )
            except (OSError, RuntimeError) as error:
                raise InputError(self.mcap, f"cannot write the MCAP file: {error}") from None
        if self.port_wanted is not None:
            try:
                self.server = foxglove.start_server(
                    name="terracld",
                    host="127.0.0.1",
                    port=self.port_wanted,
                    server_listener=self.watch,
                    context=self.context,
                )
            except RuntimeError as error:  # the SDK's FoxgloveError, e.g. the port is taken
                if self.writer is not None:
                    self.writer.close()
                    self.partial.unlink(missing_ok=True)
                raise TerraError(f"--port {self.port_wanted}: {error}") from None
        ctx = self.context
        self.channels = {
            "levels": GridChannel(TOPICS["levels"], context=ctx),
            "points": PointCloudChannel(TOPICS["points"], context=ctx),
            "tf": FrameTransformChannel(TOPICS["tf"], context=ctx),
            "vehicle": SceneUpdateChannel(TOPICS["vehicle"], context=ctx),
        }
        return self

    def wait_for_client(self, timeout: float) -> bool:
        """Block until a client subscribes to the levels channel, at most ``timeout`` s."""
        return self.watch.subscribed.wait(timeout)

    def add(self, result: StreamResult, points: np.ndarray, stamp_ns: int) -> None:
        m = self.messages
        z = result.fmap.z_ground if result.fmap is not None else float(result.pose[2, 3])
        for transform in m.transforms(result.pose, stamp_ns):
            self.channels["tf"].log(transform, log_time=stamp_ns)
        self.channels["vehicle"].log(m.vehicle(stamp_ns), log_time=stamp_ns)
        self.channels["points"].log(m.point_cloud(points, stamp_ns), log_time=stamp_ns)
        self.channels["levels"].log(m.grid(result, z, stamp_ns), log_time=stamp_ns)

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        for channel in self.channels.values():
            channel.close()
        if self.server is not None:
            self.server.stop()
        if self.writer is not None:
            self.writer.close()
            if kind is None:
                self.partial.replace(self.mcap)
            else:
                self.partial.unlink(missing_ok=True)

"""The rclpy node ``terracld``: subscriptions to the scans (sensor-data QoS) and the odometry
(unless KISS-ICP; best effort matches reliable publishers too), latched publishers of the maps
(reliable, transient local, depth 1); topics and QoS in ``docs/ros.md``."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from terracld.ros2.maps import grid_payload, terrain_payload
from terracld.ros2.messages import MessageFactory
from terracld.ros2.poses import OdometryBuffer, PoseSample, pose_matrix, stamp_ns
from terracld.ros2.slot import LatestSlot
from terracld.ros2.stats import NodeStats, Throttle
from terracld.stream.predictor import StreamResult

if TYPE_CHECKING:
    from terracld.config import TerraConfig

log = logging.getLogger("terracld.ros2")

NODE_NAME = "terracld"
ODOMETRY_DEPTH = 50  # odometry messages queued between two executor turns
# the node's topics; ``terracld ros2 --remap FROM:=TO`` renames any of them, as in ROS
POINTS_TOPIC = "/points"  # sensor_msgs/PointCloud2 scans in
ODOM_TOPIC = "/odom"  # nav_msgs/Odometry in: the body's pose in stream.map_frame
LEVELS_TOPIC = "/terracld/levels"  # nav_msgs/OccupancyGrid out
TERRAIN_TOPIC = "/terracld/terrain"  # sensor_msgs/PointCloud2 of F_t's cells out


class TerraNode:
    """The node's ROS side; a :class:`~terracld.ros2.worker.MapPublisher` for the worker."""

    def __init__(
        self,
        cfg: TerraConfig,  # the ros2 and stream sections
        slot: LatestSlot[Any],
        odometry: OdometryBuffer | None,  # None: no odometry subscription
        stats: NodeStats,
        warnings: Throttle,
        context: Any = None,  # rclpy Context
    ) -> None:
        from nav_msgs.msg import OccupancyGrid, Odometry
        from rclpy.node import Node
        from rclpy.qos import (
            DurabilityPolicy,
            QoSProfile,
            ReliabilityPolicy,
            qos_profile_sensor_data,
        )
        from sensor_msgs.msg import PointCloud2

        self.cfg, self.slot, self.odometry = cfg, slot, odometry
        self.stats, self.warnings = stats, warnings
        self.messages = MessageFactory(cfg.stream.map_frame)
        self.odometry_frame: str | None = None  # the frame of the first odometry message
        self.node = Node(NODE_NAME, context=context)
        latched = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        odometry_qos = QoSProfile(depth=ODOMETRY_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        pub, sub = self.node.create_publisher, self.node.create_subscription
        self.levels = pub(OccupancyGrid, LEVELS_TOPIC, latched)
        self.terrain = pub(PointCloud2, TERRAIN_TOPIC, latched)
        self.scans = sub(PointCloud2, POINTS_TOPIC, self.on_scan, qos_profile_sensor_data)
        self.poses = None
        if odometry is not None:
            self.poses = sub(Odometry, ODOM_TOPIC, self.on_odometry, odometry_qos)
            stats.poses = self.poses.topic_name  # as remapped

    @property
    def topics(self) -> str:
        inputs = self.scans.topic_name
        if self.poses is not None:
            inputs += f" and {self.poses.topic_name}"
        return f"{inputs} in, {self.levels.topic_name} and {self.terrain.topic_name} out"

    def on_scan(self, msg: Any) -> None:
        """Leave the scan for the worker, replacing a waiting one."""
        self.stats.count("received")
        if self.slot.put(msg):
            self.stats.count("dropped")

    def on_odometry(self, msg: Any) -> None:
        """Keep the body's pose at the message's stamp."""
        pose = msg.pose.pose
        try:
            matrix = pose_matrix(pose.position, pose.orientation)  # (4, 4) T_WB
        except ValueError as error:
            self.stats.count("bad_odometry")
            self.warnings.warn("bad_odometry", f"{self.poses.topic_name}: skipped: {error}")
            return
        if self.odometry_frame is None:
            self.odometry_frame = str(msg.header.frame_id)
            map_frame = self.cfg.stream.map_frame
            if self.odometry_frame and self.odometry_frame != map_frame:
                log.warning(
                    f"{self.poses.topic_name} is in frame {self.odometry_frame!r}, the maps "
                    f"are published in stream.map_frame={map_frame!r} (set "
                    f"--set stream.map_frame={self.odometry_frame} when they are one)"
                )
        self.odometry.add(PoseSample(stamp_ns(msg.header.stamp), matrix))
        self.stats.count("odometry")

    def publish(self, result: StreamResult, stamp_ns: int) -> None:
        """The levels and the terrain of ``result``, stamped ``stamp_ns``."""
        self.levels.publish(self.messages.occupancy_grid(grid_payload(result), stamp_ns))
        if result.fmap is not None:
            cloud = terrain_payload(result)
            self.terrain.publish(
                self.messages.point_cloud(cloud, stamp_ns, self.cfg.stream.map_frame)
            )

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def destroy(self) -> None:
        self.node.destroy_node()

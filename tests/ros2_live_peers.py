"""The peers of the live node in ``tests/test_ros2_live.py``, each a process of its own:

- ``drive``: plays a drive's scans (PointCloud2, sensor-data QoS) and, unless ``--no-odom``,
  odometry (Odometry at each scan's stamp, the body's pose T_WB = T_WL · T_BL⁻¹) on the ROS 2
  graph, at the data's rate,
  never more than one scan ahead of the node's maps; unreadable and unplaced scans where asked;
  writes the stamps it sent as JSON.
- ``listen``: keeps every OccupancyGrid of the levels topic and writes them to an ``.npz``.

``python tests/ros2_live_peers.py drive --help`` / ``listen --help``. Each prints one line when it
is matched with the node, so that a caller can start the next.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

NS = 1_000_000_000
BAD_KINDS = ("no_pose", "no_z", "malformed", "few_points")
# s at least around a skipped scan: the node's worker has taken it before the next scan comes
SKIPPED_GAP_S = 1.0


def say(line: str) -> None:
    print(line, flush=True)


def stamp_of(header) -> int:
    return int(header.stamp.sec) * NS + int(header.stamp.nanosec)


def set_stamp(header, t_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), NS)


def wait_until(node, ready, timeout_s: float) -> bool:
    import rclpy

    end = time.monotonic() + timeout_s
    while not ready():
        if time.monotonic() > end:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def float_fields(names: tuple[str, ...]) -> list:
    """PointFields of consecutive float32 values."""
    from sensor_msgs.msg import PointField

    return [PointField(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)]


def cloud_message(points: np.ndarray, t_ns: int, frame_id: str = "lidar"):
    """An unorganised float32 ``x y z intensity`` PointCloud2 of ``(N, 4)`` points."""
    from sensor_msgs.msg import PointCloud2

    msg = PointCloud2()
    msg.header.frame_id = frame_id
    set_stamp(msg.header, t_ns)
    msg.height, msg.width = 1, len(points)
    msg.fields = float_fields(("x", "y", "z", "intensity"))
    msg.is_bigendian, msg.is_dense = False, True
    msg.point_step, msg.row_step = 16, 16 * len(points)
    msg.data = np.ascontiguousarray(points, "<f4").tobytes()
    return msg


def bad_cloud(kind: str, points: np.ndarray, t_ns: int):
    """A scan the node must skip: ``no_pose`` (a good cloud, no odometry near its stamp),
    ``no_z`` (fields x, y, intensity), ``malformed`` (one byte short of width × point_step),
    ``few_points`` (ten points: too few for KISS-ICP)."""
    msg = cloud_message(points[:10] if kind == "few_points" else points, t_ns)
    if kind == "no_z":
        msg.fields = float_fields(("x", "y", "intensity"))
        msg.point_step = 12
        msg.row_step = 12 * len(points)
        msg.data = np.ascontiguousarray(points[:, [0, 1, 3]], "<f4").tobytes()
    elif kind == "malformed":
        msg.data = msg.data[:-1]
    return msg


def odometry_message(pose_wb: np.ndarray, t_ns: int, frame_id: str = "map"):
    from nav_msgs.msg import Odometry
    from scipy.spatial.transform import Rotation

    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frame_id, "base_link"
    set_stamp(msg.header, t_ns)
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = map(float, pose_wb[:3, 3])
    q = Rotation.from_matrix(pose_wb[:3, :3]).as_quat()  # x, y, z, w
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = map(float, q)
    return msg


def parse_bad(items: list[str]) -> dict[int, list[str]]:
    """``K:KIND`` items -> {K: [KIND, ...]}: after the scan of frame K, send those."""
    after: dict[int, list[str]] = {}
    for item in items:
        frame, kind = item.split(":")
        if kind not in BAD_KINDS:
            raise SystemExit(f"--bad {item}: the kind is one of {', '.join(BAD_KINDS)}")
        after.setdefault(int(frame), []).append(kind)
    return after


def drive(args: argparse.Namespace) -> int:
    import rclpy
    from nav_msgs.msg import OccupancyGrid, Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from terracld.config import load_config
    from terracld.learning.inputs import open_sequence

    cfg = load_config(args.config, args.set)
    sequence = open_sequence(cfg, args.data, args.seq)
    indices = list(sequence.indices)[: args.frames or None]
    t_bl_inv = np.linalg.inv(cfg.vehicle.body_to_lidar())
    bad_after = parse_bad(args.bad)
    period = 1.0 / args.rate
    # s around a skipped scan: no odometry within the tolerance of its stamp, and time to take it
    apart = max(period, 2 * args.pose_tolerance, SKIPPED_GAP_S)

    rclpy.init()
    node = rclpy.create_node("terracld_test_drive")
    points = node.create_publisher(PointCloud2, args.points, qos_profile_sensor_data)
    odom = node.create_publisher(Odometry, args.odom, QoSProfile(depth=50))
    mapped: set[int] = set()  # stamps of the maps seen
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    levels = node.create_subscription(
        OccupancyGrid, args.levels, lambda m: mapped.add(stamp_of(m.header)), reliable
    )
    matched = wait_until(
        node,
        lambda: (
            points.get_subscription_count() > 0
            and (args.no_odom or odom.get_subscription_count() > 0)
            and levels.get_publisher_count() > 0
        ),
        args.match_timeout,
    )
    if not matched:
        say(f"drive: the node's topics did not match within {args.match_timeout:g} s")
        return 3
    say(f"drive: matched, {len(indices)} scans at {args.rate:g} Hz")
    now_ns = lambda: int(node.get_clock().now().nanoseconds)  # noqa: E731
    sent: list[dict] = []
    waits: list[float] = []  # s from a scan's send to its map
    next_s = time.monotonic()
    for k, frame in enumerate(sequence.frames(indices)):
        wait_until(node, lambda due=next_s: time.monotonic() >= due, period + 1)
        t_ns = now_ns()
        if not args.no_odom:
            odom.publish(odometry_message(frame.pose @ t_bl_inv, t_ns))
        points.publish(cloud_message(frame.points, t_ns))
        tic = time.monotonic()
        got = wait_until(node, lambda t=t_ns: t in mapped, args.map_timeout)
        waits.append(time.monotonic() - tic)
        sent.append({"frame": int(frame.index), "order": k, "stamp_ns": t_ns, "mapped": got})
        next_s = tic + period
        for kind in bad_after.get(int(frame.index), []):
            next_s = max(next_s, tic + apart)
            wait_until(node, lambda due=next_s: time.monotonic() >= due, apart + 1)
            t_bad = now_ns()
            points.publish(bad_cloud(kind, frame.points, t_bad))
            sent.append({"bad": kind, "after": int(frame.index), "stamp_ns": t_bad})
            next_s = time.monotonic() + apart
    wait_until(node, lambda: False, 0.5)  # the last messages leave
    args.sent.write_text(json.dumps({"sent": sent, "waits_s": waits}, indent=1))
    n_mapped = sum(1 for s in sent if s.get("mapped"))
    others = len(sent) - len(indices)
    say(f"drive: sent {len(indices)} scans and {others} others; {n_mapped} mapped")
    node.destroy_node()
    rclpy.shutdown()
    return 0


def listen(args: argparse.Namespace) -> int:
    import rclpy
    from nav_msgs.msg import OccupancyGrid
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("terracld_test_listen")
    grids: list = []
    qos = QoSProfile(
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    sub = node.create_subscription(OccupancyGrid, args.levels, grids.append, qos)
    if not wait_until(node, lambda: sub.get_publisher_count() > 0, args.match_timeout):
        say(f"listen: no publisher of {args.levels} within {args.match_timeout:g} s")
        return 3
    say(f"listen: matched on {args.levels}")
    end = time.monotonic() + args.timeout
    while not stop.is_set() and time.monotonic() < end and len(grids) < args.count:
        rclpy.spin_once(node, timeout_sec=0.05)
    save_grids(grids, args.out)
    say(f"listen: {len(grids)} maps")
    node.destroy_node()
    rclpy.shutdown()
    return 0


def save_grids(grids: list, out: Path) -> None:
    """The OccupancyGrids as arrays, one row each (``data``: every grid's cells, one after the
    other, ``size`` of them each): stamp, frame, size, resolution, origin, cells."""
    info = [g.info for g in grids]
    position = [i.origin.position for i in info]
    turn = [i.origin.orientation for i in info]
    cells = [np.asarray(g.data, np.int8) for g in grids]
    np.savez(
        out,
        stamp_ns=np.array([stamp_of(g.header) for g in grids], np.int64),
        frame_id=np.array([g.header.frame_id for g in grids], str),
        width=np.array([i.width for i in info], np.int64),
        height=np.array([i.height for i in info], np.int64),
        resolution=np.array([i.resolution for i in info], np.float64),
        origin=np.array([[p.x, p.y, p.z] for p in position], np.float64).reshape(-1, 3),
        orientation=np.array([[q.x, q.y, q.z, q.w] for q in turn], np.float64).reshape(-1, 4),
        size=np.array([len(c) for c in cells], np.int64),
        data=np.concatenate(cells) if cells else np.zeros(0, np.int8),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    roles = parser.add_subparsers(dest="role", required=True)
    d = roles.add_parser("drive", help="play a drive's scans and odometry")
    d.add_argument("--data", type=Path, required=True)
    d.add_argument("--seq", required=True)
    d.add_argument("--config", type=Path)
    d.add_argument("--set", action="append", default=[])
    d.add_argument("--frames", type=int, default=0, help="the first N scans (0: all)")
    d.add_argument("--rate", type=float, required=True, help="Hz, the data's scan rate")
    d.add_argument("--points", default="/points")
    d.add_argument("--odom", default="/odom")
    d.add_argument("--no-odom", action="store_true", help="send no odometry (KISS-ICP's poses)")
    d.add_argument("--levels", default="/terracld/levels")
    d.add_argument("--bad", action="append", default=[], help=f"K:KIND, KIND in {BAD_KINDS}")
    d.add_argument("--pose-tolerance", type=float, default=0.2, help="s, ros2.pose_tolerance_s")
    d.add_argument("--map-timeout", type=float, default=20.0, help="s to wait for a scan's map")
    d.add_argument("--match-timeout", type=float, default=30.0)
    d.add_argument("--sent", type=Path, required=True, help="JSON of the stamps sent")
    d.set_defaults(run=drive)
    s = roles.add_parser("listen", help="keep the OccupancyGrids of the levels topic")
    s.add_argument("--levels", default="/terracld/levels")
    s.add_argument("--count", type=int, default=10**9, help="stop after this many maps")
    s.add_argument("--timeout", type=float, default=120.0)
    s.add_argument("--match-timeout", type=float, default=30.0)
    s.add_argument("--out", type=Path, required=True)
    s.set_defaults(run=listen)
    args = parser.parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

"""One run of the node: ROS 2 started, the worker on its thread, the executor spun on the main
thread until SIGINT or SIGTERM, then the slot closed, the worker's scan finished, the node
destroyed, and ``OUT/latency.json`` written whole (also at every status line)."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from terracld.errors import ConfigError, TerraError
from terracld.io import atomic_write_text
from terracld.ros2.poses import OdometryBuffer, OdometryPoses
from terracld.ros2.slot import LatestSlot
from terracld.ros2.stats import NodeStats, Throttle
from terracld.ros2.worker import ScanPoses, ScanWorker, WorkerSettings
from terracld.stream.predictor import MapStream
from terracld.stream.session import ready_for_the_deadline

if TYPE_CHECKING:
    from terracld.config import TerraConfig

ROS_MISSING = "terracld ros2 needs the ROS 2 wheels: pip install 'terracld[ros2]' (or ./setup.sh)"
SPIN_S = 0.1  # s, the executor's wait for work; a stop is seen within it
WORKER_STOP_S = 60.0  # s, the worker's time to finish the scan it holds
LATENCY_FILE = "latency.json"


def require_ros() -> None:
    """Raise a one-line :class:`TerraError` unless rclpy and the message packages import."""
    try:
        import rclpy  # noqa: F401
        from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: F401
        from sensor_msgs.msg import PointCloud2  # noqa: F401
    except ImportError as error:  # a package missing, or its native libraries
        detail = "" if isinstance(error, ModuleNotFoundError) else f" ({error})"
        raise TerraError(ROS_MISSING + detail) from None


def stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def stop_on_signals(stop: threading.Event) -> dict[int, Any]:
    """SIGINT and SIGTERM set ``stop`` (main thread only); the handlers they replace."""
    if threading.current_thread() is not threading.main_thread():
        return {}

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    return {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}


def write_latency(out_dir: Path, stats: NodeStats, stream: MapStream) -> dict:
    """Write ``OUT/latency.json``: the node's summary (and a learning stream's)."""
    summary = stats.summary()
    learn = stream.summary()
    if learn is not None:
        summary["learn"] = learn
    atomic_write_text(out_dir / LATENCY_FILE, json.dumps(summary, indent=2))
    return summary


def scan_poses(cfg: TerraConfig) -> tuple[ScanPoses, OdometryBuffer | None]:
    """The scans' pose source of ``odometry.poses`` and the odometry buffer the node fills
    (None with KISS-ICP)."""
    t_body_lidar = cfg.vehicle.body_to_lidar()
    if cfg.odometry.poses == "kiss-icp":
        from terracld.odometry.run import odometry_kwargs
        from terracld.ros2.kiss_poses import KissProcess

        return KissProcess(odometry_kwargs(cfg), t_body_lidar, cfg.stream.rate), None
    from terracld.ros2.node import ODOM_TOPIC

    buffer, r = OdometryBuffer(), cfg.ros2
    return OdometryPoses(buffer, t_body_lidar, r.pose_tolerance_s, ODOM_TOPIC), buffer


def ros_arguments(remaps: Sequence[str]) -> list[str]:
    """The ROS arguments of the node: each remapping rule ``FROM:=TO`` after ``-r``; a rule
    without ``:=`` or with an empty side is a ConfigError naming it."""
    from terracld.errors import ConfigError

    for rule in remaps:
        source, sep, target = rule.partition(":=")
        if not sep or not source or not target:
            raise ConfigError(
                f"--remap {rule!r}: a rule reads FROM:=TO, e.g. /points:=/ouster/points"
            )
    return ["--ros-args", *(a for rule in remaps for a in ("-r", rule))] if remaps else []


def check_remaps(remaps: Sequence[str]) -> None:
    """Raise :class:`ConfigError` for a remapping rule that rcl cannot parse."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    args = ros_arguments(remaps)
    if not args:
        return
    context = rclpy.Context()
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as error:  # rcl's RCLError, naming the rule
        if "remap rule" not in str(error):
            raise
        rule = str(error).partition("'-r ")[2].partition("'")[0]
        raise ConfigError(
            f"--remap {rule!r}: ROS cannot parse it (a topic name holds letters, digits, _ and /)"
        ) from None
    context.try_shutdown()


def run_node(
    cfg: TerraConfig,
    stream: MapStream,
    out_dir: Path,
    quiet: bool = False,
    stamps_s: dict[int, float] | None = None,  # scan index -> stamp (s), written for the stream
    stop: threading.Event | None = None,  # SIGINT and SIGTERM set it
    echo: Callable[[str], None] = stderr_line,
    remaps: Sequence[str] = (),  # ROS remapping rules FROM:=TO, as ``--ros-args -r`` takes
) -> dict:
    """Serve the stream as the ROS 2 node until ``stop``; the summary in ``latency.json``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import get_rmw_implementation_identifier

    from terracld.ros2.node import TerraNode

    ready_for_the_deadline(stream)  # before the subscription: no scan waits on it
    r = cfg.ros2
    stop = stop or threading.Event()
    slot: LatestSlot[Any] = LatestSlot()
    args = ros_arguments(remaps)
    poses, odometry = scan_poses(cfg)
    stats = NodeStats(cfg.stream.rate, poses.name)
    warnings = Throttle(r.status_every_s or 5.0)
    context = rclpy.Context()
    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    replaced = stop_on_signals(stop)
    node = worker = None
    try:
        node = TerraNode(cfg, slot, odometry, stats, warnings, context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node.node)
        settings = WorkerSettings(node.scans.topic_name)
        worker = ScanWorker(
            stream, slot, poses, node, stats, settings, node.now_ns, warnings, stamps_s
        )
        worker.start()
        rmw = get_rmw_implementation_identifier()
        source = f"; poses from {poses.name}" if odometry is None else ""
        echo(f"ros2: node {node.node.get_name()} ({rmw}): {node.topics}{source}; Ctrl-C ends it")
        due = time.monotonic() + r.status_every_s
        while not stop.is_set() and worker.error is None:
            executor.spin_once(timeout_sec=SPIN_S)
            if r.status_every_s and time.monotonic() >= due:
                due = time.monotonic() + r.status_every_s
                if not quiet:
                    echo(stats.status_line())
                write_latency(out_dir, stats, stream)
    finally:
        for sig, handler in replaced.items():
            signal.signal(sig, handler)
        if slot.close():
            stats.count("dropped")
        if worker is not None:
            worker.join(WORKER_STOP_S)
        if node is not None:
            node.destroy()
        poses.close()
        context.try_shutdown()
    if worker.error is not None:
        raise worker.error
    summary = write_latency(out_dir, stats, stream)
    echo(stats.status_line(whole=True))
    return summary

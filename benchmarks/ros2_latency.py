"""``terracld ros2`` live: end-to-end latency of real KITTI scans through the node, in periods.

Three processes on a ROS 2 domain of their own (``ROS_DOMAIN_ID`` from the pid, discovery on
this machine only): the node (``python -m terracld ros2 --model MODEL --config
configs/kitti.yaml``), and a player that publishes the ten KITTI scans of
``../shared/data/kitti-odometry-00`` as PointCloud2 (sensor-data QoS, as a LiDAR driver does) with
their poses as Odometry, looped to ``--scans`` at the data's own rate (``times.txt``), and
subscribes to ``/terracld/levels``. The first ``--warmup`` scans go one at a time, each after
the previous one's map (the model's start is not timed); the timed scans are sent at the
data's rate whatever the node does.

Printed, per transport of the player's clouds (``--transport``; ``large-shm``: a Fast DDS
profile with a 16 MB shared-memory segment, ``default``: Fast DDS's built-in transports, whose
512 kB segment cannot hold a 1.9 MB best-effort cloud): the counts (sent, received by the
node, mapped, dropped by the node's latest-scan slot, lost between the processes), the
end-to-end latency median and p95 as ratios of the LiDAR period (``stream.rate``, 10 Hz: 0.1 s)
from the scan's stamp to the map's publication (the node's ``latency.json``) and to its
arrival at the subscriber, the node's stage times, and the three targets (median ≤ 1.0 period,
p95 ≤ 1.5, no scan lost or dropped), judged on the timed scans at the subscriber: the node's own
figures include the warm-up, and a map's arrival comes after its publication.

With ``--odometry kiss-icp`` the node registers each scan with KISS-ICP (``terracld ros2
--odometry kiss-icp``) and the player sends no odometry; the scans then go forth and back
(0 … 9, 9 … 0, 0 …), a drive that KISS-ICP can follow where a loop from 9 to 0 is a jump, with
``odometry.max_accel=100`` (m/s²): the drive stops dead at each end, 76 m/s² at 7.2 m/s.

    .venv/bin/python benchmarks/ros2_latency.py --model DEMO/experiment/runs/cld/model.pt
        [--data ../shared/data/kitti-odometry-00] [--seq 00] [--scans 50] [--warmup 3]
        [--transport large-shm default] [--odometry recorded kiss-icp] [--out DIR]
        [--set KEY=VALUE ...]

The model's ``student.pt`` beside ``model.pt`` is used when present (``stream.predictor:
auto``); a model without one streams with the teacher (said in the output). On a CPU shared
with other processes the figures are those of the share the node got; the load average is
printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from terracld.ros2.transport import LARGE_SHM_PROFILE

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "data" / "kitti-odometry-00"
NS = 1_000_000_000
UP_LINE = "ros2: node terracld"
START_S = 180.0  # s, the node's start (imports, model)
TRANSPORTS = ("large-shm", "default")
ODOMETRY = ("recorded", "kiss-icp")
KISS_SETS = ["odometry.max_accel=100"]  # m/s²: the forth-and-back drive stops dead at its ends


# -- the player (a process of its own: its Fast DDS profile is read once per process) ---------


def set_stamp(header, t_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(t_ns), NS)


def cloud_message(points: np.ndarray):
    import array

    from sensor_msgs.msg import PointCloud2, PointField

    msg = PointCloud2()
    msg.header.frame_id = "velodyne"
    msg.height, msg.width = 1, len(points)
    names = ("x", "y", "z", "intensity")
    msg.fields = [
        PointField(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)
    ]
    msg.is_bigendian, msg.is_dense = False, True
    msg.point_step, msg.row_step = 16, 16 * len(points)
    data = array.array("B")
    data.frombytes(np.ascontiguousarray(points, "<f4").tobytes())
    msg.data = data
    return msg


def odometry_message(pose_wb: np.ndarray):
    from nav_msgs.msg import Odometry
    from scipy.spatial.transform import Rotation

    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "map", "base_link"
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = map(float, pose_wb[:3, 3])
    q = Rotation.from_matrix(pose_wb[:3, :3]).as_quat()
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = map(float, q)
    return msg


def play(job: dict) -> dict:
    """Publish the scans (warm-up one at a time, then timed at the data's period); the sent
    stamps and the arrival time (ns, the same clock) of each map by its stamp."""
    import rclpy
    from nav_msgs.msg import OccupancyGrid, Odometry
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from terracld.config import load_config
    from terracld.learning.inputs import open_sequence
    from terracld.ros2.node import LEVELS_TOPIC, ODOM_TOPIC, POINTS_TOPIC

    kiss = job["odometry"] == "kiss-icp"
    cfg = load_config(Path(job["config"]), job["sets"])
    sequence = open_sequence(cfg, Path(job["data"]), job["seq"])
    t_bl_inv = np.linalg.inv(cfg.vehicle.body_to_lidar())
    frames = list(sequence.frames(list(sequence.indices)))
    clouds = [cloud_message(f.points) for f in frames]
    odoms = [odometry_message(f.pose @ t_bl_inv) for f in frames]
    stamps = np.asarray(sequence.stamps, float) * 1e-9 if sequence.stamps is not None else None
    period = float(np.median(np.diff(stamps))) if stamps is not None else 1 / cfg.stream.rate
    n = len(frames)
    cycle = [*range(n), *range(n - 1, -1, -1)] if kiss else list(range(n))  # frame of each send

    rclpy.init()
    node = rclpy.create_node("terracld_bench_player")
    points = node.create_publisher(PointCloud2, POINTS_TOPIC, qos_profile_sensor_data)
    odom = node.create_publisher(Odometry, ODOM_TOPIC, QoSProfile(depth=50))
    arrived: dict[int, int] = {}
    now_ns = lambda: int(node.get_clock().now().nanoseconds)  # noqa: E731

    def on_map(msg) -> None:
        arrived.setdefault(msg.header.stamp.sec * NS + msg.header.stamp.nanosec, now_ns())

    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    levels = node.create_subscription(OccupancyGrid, LEVELS_TOPIC, on_map, reliable)

    def spin_until(ready, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not ready():
            left = end - time.monotonic()
            if left <= 0:
                return False
            rclpy.spin_once(node, timeout_sec=min(0.01, left))
        return True

    matched = spin_until(
        lambda: (
            points.get_subscription_count() > 0
            and (kiss or odom.get_subscription_count() > 0)
            and levels.get_publisher_count() > 0
        ),
        60.0,
    )
    if not matched:
        raise SystemExit("player: the node's topics did not match within 60 s")

    def send(k: int) -> int:
        t_ns = now_ns()
        i = cycle[k % len(cycle)]
        set_stamp(odoms[i].header, t_ns)
        set_stamp(clouds[i].header, t_ns)
        if not kiss:
            odom.publish(odoms[i])
        points.publish(clouds[i])
        return t_ns

    warm: list[int] = []
    for k in range(job["warmup"]):
        t_ns = send(k)
        warm.append(t_ns)
        spin_until(lambda t=t_ns: t in arrived, 15.0)
    spin_until(lambda: False, 1.0)
    timed: list[int] = []
    start = time.monotonic()
    for k in range(job["scans"]):
        due = start + k * period
        spin_until(lambda due=due: time.monotonic() >= due, period + 1.0)
        timed.append(send(job["warmup"] + k))
    spin_until(lambda: all(t in arrived for t in timed), 5.0)
    node.destroy_node()
    rclpy.shutdown()
    return {
        "period_s": period,
        "n_frames": len(frames),
        "points": [len(f.points) for f in frames],
        "warmup": warm,
        "timed": timed,
        "arrived": {str(t): arrived[t] for t in warm + timed if t in arrived},
        "send_s": time.monotonic() - start,
    }


# -- the run: node, player, figures -------------------------------------------------------------


def domain_id() -> int:
    """A ROS_DOMAIN_ID of this run, within the 1–101 that Linux's ephemeral ports leave free."""
    return 1 + (os.getpid() * 13) % 101


def ros_env(domain: int, profile: Path | None) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    if profile is not None:
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    return env


class Node:
    """``python -m terracld ros2`` with its stdout and stderr as one list of lines."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        cmd = [sys.executable, "-m", "terracld", "ros2", *args]
        self.proc = subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_up(self, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.proc.poll() is None:
            if any(UP_LINE in line for line in self.lines):
                return True
            time.sleep(0.1)
        return False

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(10)


def percentile_periods(ms: list[float], period_ms: float) -> tuple[float, float]:
    if not ms:
        return float("nan"), float("nan")
    return float(np.median(ms)) / period_ms, float(np.percentile(ms, 95)) / period_ms


def run_transport(args: argparse.Namespace, transport: str, odometry: str, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    profile = None
    if transport == "large-shm":
        profile = out / "large_shm.xml"
        profile.write_text(LARGE_SHM_PROFILE)
    domain = domain_id() + 2 * TRANSPORTS.index(transport) + ODOMETRY.index(odometry)
    node_sets = [*args.set, *(KISS_SETS if odometry == "kiss-icp" else [])]
    sets = [a for s in node_sets for a in ("--set", s)]
    node_args = ["--model", str(args.model), "--out", str(out / "node"), "--odometry", odometry]
    node = Node([*node_args, "--config", str(args.config), *sets], ros_env(domain, None))
    try:
        if not node.wait_up(START_S):
            raise SystemExit("the node did not come up:\n" + "\n".join(node.lines))
        job = {
            "config": str(args.config), "sets": args.set, "data": str(args.data),
            "seq": args.seq, "warmup": args.warmup, "scans": args.scans, "odometry": odometry,
        }  # fmt: skip
        (out / "job.json").write_text(json.dumps(job))
        play_args = ["--play", str(out / "job.json"), "--played", str(out / "played.json")]
        player = subprocess.run(
            [sys.executable, __file__, *play_args],
            env=ros_env(domain, profile),
            capture_output=True,
            text=True,
            timeout=120 + 2 * args.scans,
        )
        if player.returncode != 0:
            raise SystemExit("the player failed:\n" + player.stdout + player.stderr)
        time.sleep(0.5)
    finally:
        returncode = node.stop()
    played = json.loads((out / "played.json").read_text())
    latency = json.loads((out / "node" / "latency.json").read_text())
    title = next((k for k, line in enumerate(node.lines) if "stream latency" in line), None)
    table = next((k for k, line in enumerate(node.lines) if line.startswith("┏")), None)
    who = " ".join(line.strip() for line in node.lines[title:table]) if title is not None else ""
    return {
        "transport": transport,
        "odometry": odometry,
        "played": played,
        "latency": latency,
        "node_returncode": returncode,
        "predictor": re.sub(r"^stream latency, \d+ frames, ", "", who),
        "warnings": [line for line in node.lines if line.startswith("terracld: warning:")],
    }


def report(args: argparse.Namespace, result: dict) -> list[str]:
    played, latency = result["played"], result["latency"]
    counts = latency["counts"]
    period_ms = latency["lidar_period_ms"]
    warm, timed = played["warmup"], played["timed"]
    arrived = played["arrived"]
    warm_mapped = sum(str(t) in arrived for t in warm)  # the warm-up scans that reached it
    received = counts["received"] - warm_mapped
    mapped = counts["maps"] - warm_mapped
    lost = len(timed) - received
    at_subscriber = [(arrived[str(t)] - t) * 1e-6 for t in timed if str(t) in arrived]
    times = sorted(arrived[str(t)] for t in timed if str(t) in arrived)
    rate = (len(times) - 1) / ((times[-1] - times[0]) * 1e-9) if len(times) > 2 else 0.0
    node_e2e = latency["end_to_end"]
    sub_median, sub_p95 = percentile_periods(at_subscriber, period_ms)
    total = latency["stages"]["total"]
    # the targets, on the timed scans: stamp -> map at the subscriber bounds stamp -> published
    median_ok = sub_median <= 1.0
    p95_ok = sub_p95 <= 1.5
    none_lost = lost == 0 and counts["dropped"] == 0
    pts = played["points"]
    stages = ", ".join(
        f"{s} {latency['stages'][s]['median_ms']:.0f}"
        for s in ("read", "fuse", "features", "predict", "write")
        if s in latency["stages"]
    )
    load = os.getloadavg()[0]
    yes = lambda ok: "yes" if ok else "NO"  # noqa: E731
    return [
        f"transport {result['transport']}, poses {latency.get('poses', result['odometry'])}: "
        f"KITTI {args.seq}, {played['n_frames']} scans of "
        f"{min(pts) / 1e3:.0f}–{max(pts) / 1e3:.0f} k points ({16 * max(pts) / 1e6:.1f} MB) "
        f"{'forth and back' if result['odometry'] == 'kiss-icp' else 'looped'} to "
        f"{len(timed)} at their own period {played['period_s'] * 1e3:.1f} ms "
        f"(after {len(warm)} warm-up scans, {warm_mapped} mapped); node: "
        f"{result['predictor'] or 'see its output'}; "
        f"load average {load:.1f} on {os.cpu_count()} CPUs",
        f"  counts: sent {len(timed)}, received by the node {received}, mapped {mapped}, "
        f"dropped by the node {counts['dropped']}, lost between the processes {lost}, "
        f"maps at the subscriber {len(at_subscriber)}; without pose {counts['no_pose']}, "
        f"unreadable {counts['bad_cloud']}",
        f"  end to end, scan stamp -> map published (node, {latency['frames']} maps with the "
        f"warm-up): median {node_e2e['median_ms'] / period_ms:.2f} periods "
        f"({node_e2e['median_ms']:.0f} ms), p95 {node_e2e['p95_ms'] / period_ms:.2f} "
        f"({node_e2e['p95_ms']:.0f} ms)",
        f"  end to end, scan stamp -> map at the subscriber ({len(at_subscriber)} timed scans): "
        f"median {sub_median:.2f} periods, p95 {sub_p95:.2f}",
        f"  node stages: total median {total['median_ms'] / period_ms:.2f} periods, p95 "
        f"{total['p95_ms'] / period_ms:.2f}; medians ms: {stages}; maps at the subscriber "
        f"at {rate:.1f} Hz",
        f"  targets, on the timed scans at the subscriber: median <= 1.0 period "
        f"{yes(median_ok)}; p95 <= 1.5 {yes(p95_ok)}; no scan lost or dropped {yes(none_lost)}",
        *(f"  node {line}" for line in result["warnings"][:5]),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, help="model.pt (student.pt beside it is used)")
    parser.add_argument("--data", type=Path, default=KITTI)
    parser.add_argument("--seq", default="00")
    parser.add_argument("--config", type=Path, default=ROOT / "configs" / "kitti.yaml")
    parser.add_argument("--set", action="append", default=[], help="node and player settings")
    parser.add_argument("--scans", type=int, default=50, help="timed scans (the data looped)")
    parser.add_argument("--warmup", type=int, default=3, help="scans sent one at a time first")
    parser.add_argument("--transport", nargs="+", choices=TRANSPORTS, default=["large-shm"])
    parser.add_argument("--odometry", nargs="+", choices=ODOMETRY, default=["recorded"])
    parser.add_argument("--out", type=Path, help="the nodes' folders (default: a temporary one)")
    parser.add_argument("--play", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--played", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.play is not None:
        args.played.write_text(json.dumps(play(json.loads(args.play.read_text()))))
        return
    if args.model is None or not args.model.is_file():
        raise SystemExit(f"--model: {args.model} is not a model.pt")
    if not (args.model.parent / "student.pt").is_file():
        print(f"no student.pt beside {args.model}: the node streams with the teacher")
    if not (args.data / "sequences" / args.seq).is_dir():
        raise SystemExit(f"--data: no sequences/{args.seq} in {args.data}")
    with tempfile.TemporaryDirectory(prefix="ros2_latency_") as tmp:
        out = args.out or Path(tmp)
        for transport in args.transport:
            for odometry in args.odometry:
                result = run_transport(args, transport, odometry, out / transport / odometry)
                print("\n".join(report(args, result)), flush=True)


if __name__ == "__main__":
    main()

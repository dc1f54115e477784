"""``terracld ros2`` on a real ROS 2 graph, no mocks: three processes on a DDS domain of their
own. A drive process (``tests/ros2_live_peers.py drive``) plays a simulated route's scans as
PointCloud2 and its poses as Odometry, the node (``python -m terracld ros2``) maps them, a
listener process (``ros2_live_peers.py listen``) keeps every OccupancyGrid it publishes on
``/terracld/levels``; the maps are compared with ``terracld stream``'s on the same scans with the
same model. Skipped where rclpy or the message packages do not import (the ``ros2`` extra)."""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import yaml

NO_ROS = "the ROS 2 wheels (pip install 'terracld[ros2]') are absent"
for _module in ("rclpy", "sensor_msgs.msg", "nav_msgs.msg"):
    pytest.importorskip(_module, reason=NO_ROS)

from terracld.data.ontology import Level  # noqa: E402
from terracld.ros2.transport import LARGE_SHM_PROFILE  # noqa: E402
from terracld.stream.export import load_export  # noqa: E402

PEERS = Path(__file__).with_name("ros2_live_peers.py")
DRIVE = "00002"
POINTS_TOPIC = "/sim/lidar/points"  # not the node's /points: --remap renames it
# Skipped scans, each after a good one: ``frame:kind`` (ros2_live_peers.BAD_KINDS). The two
# unreadable clouds lie farther apart than ros2.status_every_s, the period of a warning kind.
BAD = ("2:no_pose", "5:no_z", "10:malformed")
STATUS_EVERY_S = 1.0
KISS_BAD = 4  # the frame after whose scan the drive without odometry sends ten points
# The bag's levels (rosbag_out.OCCUPANCY), as docs/ros.md gives them
OCCUPANCY = {Level.TRAVERSABLE: 0, Level.RISKY: 50, Level.NON_TRAVERSABLE: 100}
UNKNOWN = -1
WARNING_LINE = {
    "no_pose": re.compile(r"scan at [0-9.]+ s skipped: no odometry within"),
    "no_z": re.compile(r"PointCloud2 skipped: has no field 'z'"),
    "malformed": re.compile(r"PointCloud2 skipped: data holds \d+ bytes, width × height"),
}
UP_LINE = "ros2: node terracld"
START_S, RUN_S = 90.0, 120.0  # s: the node's start (imports, model), a whole drive
_domains = itertools.count()


def domain_id() -> int:
    """A ROS_DOMAIN_ID for one run: from the pid and a counter, within the 1–101 that Linux's
    ephemeral ports leave free."""
    return 1 + (os.getpid() * 7 + next(_domains)) % 101


def ros_env(domain: int, profile: Path | None = None) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    if profile is not None:
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    return env


def terracld(*args: object) -> subprocess.CompletedProcess:
    from conftest import run_terracld

    return run_terracld(*args)


def drive_frames(world: Path) -> list[int]:
    """The frame numbers of the drive's scans, as terracld's reader lists them."""
    from terracld.config import load_config
    from terracld.learning.inputs import open_sequence

    return list(open_sequence(load_config(world / "world_config.yaml"), world, DRIVE).indices)


def world_rate(world: Path) -> float:
    """Hz, the simulated LiDAR's scan rate (``sim_config.yaml``)."""
    return float(yaml.safe_load((world / "sim_config.yaml").read_text())["lidar"]["rate"])


@pytest.fixture(scope="module")
def model(quick_model_3: Path) -> Path:
    """The tiny model of ``terracld benchmark --quick``, trained on the training route."""
    return quick_model_3


@pytest.fixture(scope="module")
def reference(tiny_world_3: Path, model: Path, tmp_path_factory) -> Path:
    """``terracld stream`` of the drive with the model: P_NNNNNN.npz and the bag (``ref/bag``)."""
    out = tmp_path_factory.mktemp("ros2_reference")
    done = terracld(
        "stream", tiny_world_3, "--seq", DRIVE, "--model", model, "--out", out, "--png-every",
        "0", "--bag", out / "bag", "-q", "--config", tiny_world_3 / "world_config.yaml",
        "--set", f"stream.rate={world_rate(tiny_world_3)}",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    return out


@dataclass
class NodeProcess:
    """``python -m terracld ros2`` with its stdout and stderr read, line by line, as one."""

    proc: subprocess.Popen
    lines: list[str] = field(default_factory=list)

    @classmethod
    def start(cls, args: list[object], env: dict[str, str]) -> NodeProcess:
        cmd = [sys.executable, "-m", "terracld", "ros2", *map(str, args)]
        proc = subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
        )
        node = cls(proc)
        threading.Thread(target=node._read, daemon=True).start()
        return node

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text: str, timeout_s: float) -> str | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            found = next((line for line in self.lines if text in line), None)
            if found is not None or self.proc.poll() is not None:
                return found
            time.sleep(0.1)
        return None

    def stop(self, timeout_s: float = 60.0) -> int:
        """SIGINT (Ctrl-C), then the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout_s)
        finally:
            self.kill()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    @property
    def output(self) -> str:
        return "\n".join(self.lines)


@dataclass
class LiveRun:
    """What one drive through the node left: the node's output and exit status, its
    ``latency.json``, the stamps the drive sent and the grids the listener received."""

    lines: list[str]
    returncode: int
    latency: dict
    sent: list[dict]
    grids: dict[str, np.ndarray]

    def grid_at(self, stamp_ns: int) -> list[int]:
        return [k for k, s in enumerate(self.grids["stamp_ns"]) if s == stamp_ns]

    def cells(self, k: int) -> np.ndarray:
        start = int(self.grids["size"][:k].sum())
        return self.grids["data"][start : start + int(self.grids["size"][k])]


def start_peer(role: str, args: list[object], env: dict[str, str]) -> subprocess.Popen:
    cmd = [sys.executable, str(PEERS), role, *map(str, args)]
    out = subprocess.PIPE
    return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, text=True)


def first_line(proc: subprocess.Popen) -> str:
    return proc.stdout.readline().strip()


PROBE_PUBLISHER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("terracld_probe_pub")
pub = node.create_publisher(String, "/terracld_probe", 10)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    pub.publish(String(data="probe"))
    time.sleep(0.1)
"""


@pytest.fixture(scope="module")
def dds_between_processes() -> None:
    """Skips the module where DDS carries no message between two processes of this machine
    (a sandbox without loopback discovery): what the live tests need, told apart from a fault
    of the node."""
    import rclpy
    from std_msgs.msg import String

    env = ros_env(domain_id())
    wait_s = 20.0
    publisher = subprocess.Popen(
        [sys.executable, "-c", PROBE_PUBLISHER, str(wait_s)], env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update({k: env[k] for k in saved})
    context = rclpy.Context()
    got: list[str] = []
    try:
        rclpy.init(context=context)
        node = rclpy.create_node("terracld_probe_sub", context=context)
        node.create_subscription(String, "/terracld_probe", lambda m: got.append(m.data), 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        end = time.monotonic() + wait_s
        while not got and time.monotonic() < end and publisher.poll() is None:
            executor.spin_once(timeout_sec=0.2)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        publisher.kill()
        publisher.wait()
    if not got:
        pytest.skip(f"no DDS message between two processes here within {wait_s:g} s")


def drive_through_node(
    world: Path, model: Path, tmp: Path, bad: tuple[str, ...], node_extra=(), drive_extra=()
) -> LiveRun:
    """The node, the listener and the drive of the route on a domain of their own, the drive
    with the scans of ``bad`` among its own; the node ended with SIGINT."""
    profile = tmp / "large_shm.xml"
    profile.write_text(LARGE_SHM_PROFILE)
    env = ros_env(domain_id())
    rate = world_rate(world)
    config = world / "world_config.yaml"
    node_args = [
        "--model", model, "--out", tmp / "node", "--config", config,
        "--remap", f"/points:={POINTS_TOPIC}",
        "--set", f"ros2.status_every_s={STATUS_EVERY_S}", "--set", f"stream.rate={rate}",
        *node_extra,
    ]  # fmt: skip
    drive_args = [
        sys.executable, PEERS, "drive", "--data", world, "--seq", DRIVE,
        "--config", config, "--rate", rate, "--points", POINTS_TOPIC,
        "--sent", tmp / "sent.json", *[a for b in bad for a in ("--bad", b)], *drive_extra,
    ]  # fmt: skip
    node = NodeProcess.start(node_args, env)
    peers: list[subprocess.Popen] = []
    try:
        assert node.wait_for(UP_LINE, START_S), "the node did not come up:\n" + node.output
        n_scans = len(drive_frames(world))
        listen = start_peer(
            "listen", ["--out", tmp / "grids.npz", "--count", n_scans, "--timeout", RUN_S], env
        )
        peers.append(listen)
        assert first_line(listen).startswith("listen: matched"), listen.stdout.read()
        drive = subprocess.run(
            [str(a) for a in drive_args],
            env=ros_env(env["ROS_DOMAIN_ID"], profile),
            capture_output=True,
            text=True,
            timeout=RUN_S,
        )
        assert drive.returncode == 0, drive.stdout + drive.stderr
        listen.wait(30)
        assert listen.returncode == 0, listen.stdout.read()
        returncode = node.stop()
    finally:
        for proc in peers:
            if proc.poll() is None:
                proc.kill()
        node.kill()
    with np.load(tmp / "grids.npz") as grids:
        arrays = {key: grids[key] for key in grids.files}
    return LiveRun(
        lines=node.lines,
        returncode=returncode,
        latency=json.loads((tmp / "node" / "latency.json").read_text()),
        sent=json.loads((tmp / "sent.json").read_text())["sent"],
        grids=arrays,
    )


@pytest.fixture(scope="module")
def live(tiny_world_3: Path, model: Path, tmp_path_factory, dds_between_processes) -> LiveRun:
    """The drive with its odometry and the scans of ``BAD``."""
    return drive_through_node(tiny_world_3, model, tmp_path_factory.mktemp("ros2_live"), BAD)


@pytest.fixture(scope="module")
def live_kiss(tiny_world_3: Path, model: Path, tmp_path_factory, dds_between_processes) -> LiveRun:
    """The drive without odometry, the node with ``--odometry kiss-icp``, a scan of ten points
    after frame ``KISS_BAD``'s."""
    tmp = tmp_path_factory.mktemp("ros2_live_kiss")
    bad = (f"{KISS_BAD}:few_points",)
    return drive_through_node(
        tiny_world_3, model, tmp, bad, ["--odometry", "kiss-icp"], ["--no-odom"]
    )


def expected_occupancy(level: np.ndarray) -> np.ndarray:
    """``(n, n)`` [i, j] occupancy of a map's levels: 0, 50, 100, unknown −1."""
    occ = np.full(level.shape, UNKNOWN, np.int8)
    for value, cost in OCCUPANCY.items():
        occ[level == value] = cost
    return occ


def bag_levels(bag: Path, rate: float) -> dict[int, object]:
    """Frame -> the OccupancyGrid of ``terracld stream --bag`` (stamped frame / rate)."""
    from rosbags.highlevel import AnyReader

    from terracld.stream.rosbag_out import typestore

    out = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        for conn, stamp, raw in reader.messages():
            if conn.topic == "/terracld/levels":
                out[round(stamp * 1e-9 * rate)] = reader.deserialize(raw, conn.msgtype)
    return out


@pytest.mark.timeout(300)
def test_every_scan_gets_the_streams_map_cell_for_cell(
    live: LiveRun, reference: Path, tiny_world_3: Path
):
    """Each scan the drive sends gets exactly one OccupancyGrid stamped with the scan's stamp,
    in the world frame, whose cells (rows along y) are the levels of ``terracld stream``'s
    P_NNNNNN.npz of that scan as 0 / 50 / 100 / −1, and whose size, resolution, origin (the
    corner of cell (0, 0), at the height and orientation of the stream's bag) are that map's."""
    scans = [s for s in live.sent if "frame" in s]
    assert [s["frame"] for s in scans] == drive_frames(tiny_world_3)
    assert all(s["mapped"] for s in scans)
    bag = bag_levels(reference / "bag", world_rate(tiny_world_3))
    for scan in scans:
        at = live.grid_at(scan["stamp_ns"])
        assert len(at) == 1, f"frame {scan['frame']}: {len(at)} grids with its stamp"
        k = at[0]
        ref = load_export(reference / f"P_{scan['frame']:06d}.npz")
        n = int(ref.arrays["n"])
        g = live.grids
        assert (g["width"][k], g["height"][k], g["size"][k]) == (n, n, n * n)
        assert g["frame_id"][k] == ref.frame_id
        assert g["resolution"][k] == pytest.approx(ref.resolution, rel=1e-6)  # float32
        assert g["origin"][k][:2] == pytest.approx([ref.x0, ref.y0], abs=1e-9)
        bagged = bag[scan["frame"]].info.origin
        assert g["origin"][k][2] == pytest.approx(bagged.position.z, abs=1e-6)
        turn = bagged.orientation
        assert g["orientation"][k] == pytest.approx([turn.x, turn.y, turn.z, turn.w])
        cells = live.cells(k).reshape(n, n)  # [j, i]
        want = expected_occupancy(ref.level)
        differ = int((cells.T != want).sum())
        assert differ == 0, f"frame {scan['frame']}: {differ} of {n * n} cells differ"
    assert len(live.grids["stamp_ns"]) == len(scans)


@pytest.mark.timeout(300)
def test_each_skipped_scan_is_one_line_and_the_node_goes_on(live: LiveRun):
    """A scan without odometry near its stamp, a cloud without ``z`` and a cloud whose data is
    not width × height × point_step bytes each give one warning line and no map; the node
    maps the next scan, counts each in ``latency.json``, and ends on SIGINT with status 0."""
    warnings = [line for line in live.lines if line.startswith("terracld: warning:")]
    bad = [s for s in live.sent if "bad" in s]
    assert sorted(s["bad"] for s in bad) == sorted(b.split(":")[1] for b in BAD)
    for kind, pattern in WARNING_LINE.items():
        hits = [line for line in warnings if pattern.search(line)]
        assert len(hits) == 1, f"{kind}: {hits}"
    assert len(warnings) == len(BAD), warnings
    assert not any("Traceback" in line for line in live.lines), "\n".join(live.lines)
    order = [s.get("frame", s.get("bad")) for s in live.sent]
    for s in bad:
        after = live.sent[order.index(s["bad"]) + 1]  # the good scan sent next
        assert "frame" in after and len(live.grid_at(after["stamp_ns"])) == 1
        assert not live.grid_at(s["stamp_ns"])
    counts = live.latency["counts"]
    n_scans = sum(1 for s in live.sent if "frame" in s)
    assert counts["received"] == n_scans + len(bad)
    assert counts["maps"] == n_scans and counts["dropped"] == 0
    assert counts["no_pose"] == 1 and counts["bad_cloud"] == 2
    assert live.returncode == 0, "\n".join(live.lines)


@pytest.mark.timeout(300)
def test_the_node_says_it_is_up_with_its_resolved_topics(live: LiveRun):
    """The node's first line names the middleware and the topics it resolved, the scans'
    from ``--remap /points:=…``."""
    up = next(line for line in live.lines if line.startswith(UP_LINE))
    assert "rmw_fastrtps_cpp" in up
    assert f"{POINTS_TOPIC} and /odom in, /terracld/levels and /terracld/terrain out" in up


@pytest.mark.timeout(120)
def test_a_missing_model_is_one_line_and_a_non_zero_exit(tmp_path: Path):
    """``terracld ros2 --model`` of a file that does not exist prints one line naming it and
    exits non-zero, before any ROS 2 participant starts (nothing written)."""
    missing = tmp_path / "no-run" / "model.pt"
    env = ros_env(domain_id())
    args = ["ros2", "--model", str(missing), "--out", str(tmp_path / "out")]
    done = subprocess.run(
        [sys.executable, "-m", "terracld", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()]
    assert done.returncode != 0
    assert len(lines) == 1 and str(missing) in lines[0], lines
    assert not (tmp_path / "out").exists()


@pytest.mark.timeout(300)
def test_without_odometry_kiss_icp_places_every_scan(live_kiss: LiveRun, tiny_world_3: Path):
    """With ``--odometry kiss-icp`` and no odometry topic the node subscribes to none, says
    where its poses come from, maps every scan of the drive, each map centred where the body
    is on the drive (within 0.6 m: cell snapping, KISS-ICP's drift) in the frame of the body
    at the first scan; the scan of ten points is one warning line and no map."""
    from terracld.config import load_config
    from terracld.learning.inputs import open_sequence

    run = live_kiss
    up = next(line for line in run.lines if line.startswith(UP_LINE))
    assert f"{POINTS_TOPIC} in, /terracld/levels and /terracld/terrain out" in up, up
    assert "/odom" not in up and "poses from KISS-ICP" in up
    assert any("poses from KISS-ICP" in line and " Hz · " in line for line in run.lines)
    warnings = [line for line in run.lines if line.startswith("terracld: warning:")]
    assert len(warnings) == 1, warnings
    skipped = r"scan at [0-9.]+ s skipped: KISS-ICP cannot register it: \d+ points after"
    assert re.search(skipped, warnings[0]) and "fewer than the 300" in warnings[0], warnings
    scans = [s for s in run.sent if "frame" in s]
    (bad,) = [s for s in run.sent if "bad" in s]
    assert not run.grid_at(bad["stamp_ns"])
    assert all(len(run.grid_at(s["stamp_ns"])) == 1 for s in scans)
    counts = run.latency["counts"]
    assert (counts["maps"], counts["no_pose"], counts["odometry"]) == (len(scans), 1, 0)
    assert run.latency["poses"] == "KISS-ICP" and run.returncode == 0
    cfg = load_config(tiny_world_3 / "world_config.yaml")
    sequence = open_sequence(cfg, tiny_world_3, DRIVE)
    body = np.stack([f.pose for f in sequence.frames(list(sequence.indices))])
    body = body @ np.linalg.inv(cfg.vehicle.body_to_lidar())  # (S, 4, 4) T_WB
    truth = (np.linalg.inv(body[0]) @ body)[:, :2, 3]  # (S, 2) m, first body frame
    origins = np.stack([run.grids["origin"][run.grid_at(s["stamp_ns"])[0]][:2] for s in scans])
    moved = origins - origins[0]  # (S, 2) m
    assert np.linalg.norm(truth[-1]) > 5.0
    assert np.abs(moved - truth).max() < 0.6, np.abs(moved - truth).max()

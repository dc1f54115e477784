"""The live node's logic without ROS: PointCloud2 decoding, the pose at a scan's stamp (from
odometry, or KISS-ICP's on the real KITTI scans, skipped where they are absent), the
latest-scan-wins slot, the counters, the map payloads and the worker's handling of one scan.
Nothing here imports rclpy."""

from __future__ import annotations

import re
import sys
import threading
import time
from contextlib import contextmanager
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from terracld.data.ontology import Level
from terracld.mapping.grid import LocalGrid
from terracld.mapping.terrain import FeatureMap
from terracld.ros2.cloud import CloudError, decode_cloud, pack_cloud
from terracld.ros2.maps import grid_payload, terrain_columns
from terracld.ros2.poses import (
    NoPose,
    OdometryBuffer,
    OdometryPoses,
    PoseSample,
    interpolate_pose,
    pose_matrix,
    stamp_ns,
)
from terracld.ros2.slot import LatestSlot
from terracld.ros2.stats import COUNTS, NodeStats, Throttle
from terracld.ros2.worker import ScanWorker, WorkerSettings
from terracld.stream.predictor import StreamResult
from terracld.stream.rosbag_out import occupancy

# -- PointCloud2 -------------------------------------------------------------------------------

F32, F64, U16, U8 = 7, 8, 4, 2


def field(name: str, offset: int, datatype: int = F32) -> SimpleNamespace:
    return SimpleNamespace(name=name, offset=offset, datatype=datatype, count=1)


def cloud_msg(table: np.ndarray, fields, width=None, height=1, row_step=None, bigendian=False):
    """A PointCloud2 look-alike over the bytes of a structured ``table``."""
    data = table.tobytes()
    step = table.dtype.itemsize
    width = len(table) if width is None else width
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0), frame_id="lidar"),
        fields=fields,
        width=width,
        height=height,
        point_step=step,
        row_step=width * step if row_step is None else row_step,
        is_bigendian=bigendian,
        data=data,
    )


def test_decodes_any_field_order_and_point_step():
    # intensity first, z before x, padding bytes between and after: 32 bytes a point
    dtype = np.dtype(
        {
            "names": ["intensity", "z", "x", "y"],
            "formats": ["<f4"] * 4,
            "offsets": [0, 8, 16, 24],
            "itemsize": 32,
        }
    )
    table = np.zeros(5, dtype)
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(5, 3)).astype(np.float32)
    table["x"], table["y"], table["z"] = xyz.T
    table["intensity"] = np.arange(5)
    fields = [field("intensity", 0), field("z", 8), field("x", 16), field("y", 24)]
    cloud = decode_cloud(cloud_msg(table, fields))
    np.testing.assert_array_equal(cloud.points[:, :3], xyz)
    np.testing.assert_array_equal(cloud.points[:, 3], np.arange(5))
    assert cloud.points.dtype == np.float32 and cloud.has_intensity and cloud.n_raw == 5


def test_drops_nan_and_padding_rows_and_reads_other_datatypes():
    dtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("intensity", "<u2")])
    table = np.zeros(4, dtype)
    table[0] = (1.0, 2.0, 3.0, 7)
    table[1] = (np.nan, 0.0, 1.0, 1)  # dropped: NaN
    table[2] = (0.0, 0.0, 0.0, 0)  # dropped: a no-return row
    table[3] = (4.0, 5.0, np.inf, 2)  # dropped: inf
    fields = [
        field("x", 0, F64),
        field("y", 8, F64),
        field("z", 16, F64),
        field("intensity", 24, U16),
    ]
    cloud = decode_cloud(cloud_msg(table, fields))
    np.testing.assert_array_equal(cloud.points, [[1, 2, 3, 7]])
    assert (cloud.n_raw, cloud.n_nonfinite, cloud.n_padding) == (4, 2, 1)
    kept = decode_cloud(cloud_msg(table, fields), keep_padding=True)
    assert len(kept.points) == 2 and kept.n_padding == 0


def test_an_organised_cloud_with_padded_rows_and_no_intensity():
    dtype = np.dtype(
        {"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 12}
    )
    grid = np.zeros((2, 3), dtype)  # 2 rows of 3 points
    grid["x"] = np.arange(6).reshape(2, 3) + 1
    grid["y"], grid["z"] = 10, 20
    grid["x"][1, 1] = np.nan
    rows = [row.tobytes() + b"\xff" * 4 for row in grid]  # 4 bytes of padding a row
    msg = cloud_msg(grid.ravel(), [field("x", 0), field("y", 4), field("z", 8)], width=3, height=2)
    msg.row_step, msg.data = 40, b"".join(rows)
    cloud = decode_cloud(msg)
    np.testing.assert_array_equal(cloud.points[:, 0], [1, 2, 3, 4, 6])
    assert not cloud.has_intensity and (cloud.points[:, 3] == 0).all()


def test_big_endian_and_array_data():
    import array

    dtype = np.dtype([("x", ">f4"), ("y", ">f4"), ("z", ">f4")])
    table = np.array([(1.5, -2.0, 0.25)], dtype)
    msg = cloud_msg(table, [field("x", 0), field("y", 4), field("z", 8)], bigendian=True)
    msg.data = array.array("B", msg.data)  # what rclpy hands a callback
    np.testing.assert_array_equal(decode_cloud(msg).points, [[1.5, -2.0, 0.25, 0.0]])


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"fields": [field("x", 0), field("y", 4)]}, "no field 'z'"),
        ({"data": b"\0" * 20}, "data holds 20 bytes"),
        ({"width": 3}, "data holds 32 bytes"),
        ({"fields": [field("x", 0), field("y", 4), field("z", 14)]}, "outside"),
        ({"fields": [field("x", 0), field("y", 4), field("z", 8, datatype=9)]}, "datatype 9"),
        ({"width": 0}, "no points"),
    ],
)
def test_unreadable_clouds_raise_one_line(change: dict, reason: str):
    table = np.zeros(2, np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "<f4")]))
    msg = cloud_msg(table, [field("x", 0), field("y", 4), field("z", 8)])
    for key, value in change.items():
        setattr(msg, key, value)
    with pytest.raises(CloudError, match=reason) as caught:
        decode_cloud(msg)
    assert "\n" not in str(caught.value)


def test_packed_cloud_decodes_back():
    columns = {"x": np.arange(3.0), "y": np.ones(3), "z": np.zeros(3) + 2, "level": [0, 1, np.nan]}
    packed = pack_cloud(columns)
    assert packed.point_step == 16 and packed.width == 3 and len(packed.data) == 48
    fields = [field(n, o) for n, o in zip(packed.names, packed.offsets, strict=True)]
    table = np.frombuffer(packed.data, np.dtype({"names": packed.names, "formats": ["<f4"] * 4}))
    np.testing.assert_array_equal(table["level"], [0, 1, np.nan])
    msg = cloud_msg(table, fields)
    np.testing.assert_array_equal(
        decode_cloud(msg).points[:, :3], [[0, 1, 2], [1, 1, 2], [2, 1, 2]]
    )


# -- poses -------------------------------------------------------------------------------------


def rigid(yaw: float, xyz) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    pose[:3, 3] = xyz
    return pose


def msg_pose(pose: np.ndarray):
    q = Rotation.from_matrix(pose[:3, :3]).as_quat()
    position = SimpleNamespace(x=pose[0, 3], y=pose[1, 3], z=pose[2, 3])
    return position, SimpleNamespace(x=q[0], y=q[1], z=q[2], w=q[3])


def test_pose_matrix_reads_a_pose_message_and_refuses_nan():
    pose = rigid(0.7, [1, 2, 3])
    np.testing.assert_allclose(pose_matrix(*msg_pose(pose)), pose, atol=1e-12)
    position, orientation = msg_pose(pose)
    orientation.w = float("nan")
    with pytest.raises(ValueError, match="finite"):
        pose_matrix(position, orientation)
    assert stamp_ns(SimpleNamespace(sec=3, nanosec=5)) == 3_000_000_005


def test_interpolation_slerps_the_rotation_and_lerps_the_translation():
    a, b = rigid(0.0, [0, 0, 0]), rigid(1.0, [2, 4, 0])
    mid = interpolate_pose(0, a, 100, b, 25)
    np.testing.assert_allclose(mid[:3, 3], [0.5, 1.0, 0.0])
    assert Rotation.from_matrix(mid[:3, :3]).as_euler("zyx")[0] == pytest.approx(0.25)


def test_the_pose_at_a_stamp_needs_odometry_on_both_sides_within_the_tolerance():
    buffer = OdometryBuffer()
    s = 1_000_000_000
    for t, pose in [(10 * s, rigid(0, [0, 0, 0])), (10 * s + s // 10, rigid(0.2, [1, 0, 0]))]:
        buffer.add(PoseSample(t, pose))
    at = buffer.pose_at(10 * s + s // 20, tolerance_s=0.2)  # half-way
    np.testing.assert_allclose(at[:3, 3], [0.5, 0, 0], atol=1e-9)
    np.testing.assert_allclose(buffer.pose_at(10 * s, 0.2), rigid(0, [0, 0, 0]))  # exact stamp
    with pytest.raises(NoPose, match="after the scan"):
        buffer.pose_at(10 * s + s // 5, 0.2)  # after the newest message
    with pytest.raises(NoPose, match="before the scan"):
        buffer.pose_at(9 * s, 0.2)
    with pytest.raises(NoPose, match="before the scan"):
        buffer.pose_at(10 * s + s // 20, tolerance_s=0.01)  # both sides farther than 10 ms


def test_the_buffer_sorts_caps_and_restarts_on_a_jump_back():
    buffer = OdometryBuffer(capacity=3)
    for t in (5, 1, 3, 4):  # out of order; the oldest beyond 3 go
        buffer.add(PoseSample(t * 10**8, rigid(0, [t, 0, 0])))
    assert len(buffer) == 3 and buffer.newest_ns == 5 * 10**8
    buffer.add(PoseSample(4 * 10**8, rigid(0, [9, 0, 0])))  # same stamp: replaced
    assert buffer.pose_at(4 * 10**8, 0.1)[0, 3] == 9
    buffer.add(PoseSample(0, rigid(0, [0, 0, 0])))  # 0.5 s back: kept
    buffer.add(PoseSample(100 * 10**9, rigid(0, [0, 0, 0])))
    buffer.add(PoseSample(10**9, rigid(0, [0, 0, 0])))  # 99 s back: a replay from its start
    assert len(buffer) == 1 and buffer.restarts == 1


def test_waiting_for_odometry_past_a_stamp():
    buffer = OdometryBuffer()
    assert not buffer.wait_past(10, timeout_s=0.01)
    timer = threading.Timer(0.05, buffer.add, [PoseSample(20, np.eye(4))])
    timer.start()
    assert buffer.wait_past(10, timeout_s=5.0)
    timer.join()


# -- the slot ----------------------------------------------------------------------------------


def test_the_latest_scan_wins_and_the_replaced_are_counted():
    slot: LatestSlot[int] = LatestSlot()
    assert slot.put(1) is False
    assert slot.put(2) is True and slot.put(3) is True
    assert slot.take(0) == 3 and slot.take(0) is None
    assert (slot.put_count, slot.dropped) == (3, 2)


def test_take_waits_and_close_wakes_it():
    slot: LatestSlot[str] = LatestSlot()
    threading.Timer(0.05, slot.put, ["scan"]).start()
    assert slot.take(5.0) == "scan"
    threading.Timer(0.05, slot.close).start()
    tic = time.monotonic()
    assert slot.take(5.0) is None and slot.closed and time.monotonic() - tic < 4
    assert slot.put("late") is False and slot.take(0) is None
    other: LatestSlot[str] = LatestSlot()
    other.put("waiting")
    assert other.close() is True and other.dropped == 1
    drained: LatestSlot[str] = LatestSlot()
    drained.put("last")
    assert drained.close(drop_waiting=False) is False and drained.put("late") is False
    assert drained.take(0) == "last" and drained.take(0) is None and drained.dropped == 0


# -- counters ----------------------------------------------------------------------------------


def test_stats_summary_and_status_line():
    stats = NodeStats(rate=10.0)
    stats.count("received", 3)
    stats.count("no_pose")
    for ms in (10.0, 20.0):
        stats.add_map({"read": 1.0, "fuse": ms, "features": 1.0, "predict": 1.0}, ms + 30)
    summary = stats.summary()
    assert summary["frames"] == 2 and summary["counts"]["maps"] == 2
    assert set(summary["counts"]) == set(COUNTS) and summary["counts"]["no_pose"] == 1
    assert summary["end_to_end"]["median_ms"] == pytest.approx(45.0)
    assert summary["stages"]["total"]["median_ms"] == pytest.approx(18.0)
    line = stats.status_line()
    assert "\n" not in line and "3 scans, 2 maps" in line and "1 without pose" in line
    with pytest.raises(KeyError):
        stats.count("no_such_counter")


def test_throttle_logs_a_kind_once_a_period(caplog):
    throttle = Throttle(every_s=60.0)
    with caplog.at_level("WARNING", logger="terracld.ros2"):
        assert throttle.warn("bad", "first") and not throttle.warn("bad", "second")
        assert throttle.warn("other", "third")
    assert [r.getMessage() for r in caplog.records] == ["first", "third"]


# -- the map payloads --------------------------------------------------------------------------

CHANNELS = ("mu_obs", "var_obs", "mu", "var", "dz", "normal_angle", "concavity", "observed")


def stream_result(n: int = 4) -> StreamResult:
    grid = LocalGrid(x0=10.0, y0=-2.0, cell_size=0.5, n=n)
    features = np.zeros((len(CHANNELS), n, n), np.float32)
    features[CHANNELS.index("mu")] = np.arange(n * n).reshape(n, n) * 0.1
    features[CHANNELS.index("observed"), :2] = 1.0  # cells i = 0, 1 observed
    level = np.full((n, n), Level.UNKNOWN, np.uint8)
    level[0, :] = Level.TRAVERSABLE
    level[1, 0] = Level.RISKY
    level[1, 1] = Level.NON_TRAVERSABLE
    cls = np.where(level == Level.UNKNOWN, 255, 1).astype(np.uint8)
    fmap = FeatureMap(features, CHANNELS, grid, z_ground=1.5)
    conf = np.where(level == Level.UNKNOWN, 0, 0.9).astype(np.float32)
    return StreamResult(0, grid, cls, level, conf, np.eye(4), {}, fmap)


def test_grid_payload_is_row_major_along_y_with_the_bag_values():
    result = stream_result()
    payload = grid_payload(result)
    n = result.grid.n
    occ = occupancy(result.level)
    assert payload.data.dtype == np.int8 and payload.data.shape == (n * n,)
    for i, j in [(0, 0), (1, 0), (1, 1), (0, 3), (3, 2)]:
        assert payload.data[j * n + i] == occ[i, j]
    assert set(np.unique(payload.data)) == {-1, 0, 50, 100}
    assert payload.origin == (10.0, -2.0, 1.5) and payload.resolution == 0.5


def test_terrain_columns_are_the_cells_with_an_elevation():
    result = stream_result()
    columns = terrain_columns(result)
    assert list(columns)[:6] == ["x", "y", "z", "level", "class", "confidence"]
    assert set(CHANNELS) <= set(columns)
    assert all(len(v) == 8 and v.dtype == np.float32 for v in columns.values())  # 2 rows of 4
    # cell (1, 2): centre (10.75, -0.75), z = z_ground + mu
    k = int(np.flatnonzero((columns["x"] == 10.75) & (columns["y"] == -0.75))[0])
    assert columns["z"][k] == pytest.approx(1.5 + 0.1 * (1 * 4 + 2))
    assert columns["level"][0] == Level.TRAVERSABLE


# -- the worker --------------------------------------------------------------------------------


class FakeStream:
    """Records the scans it is stepped with; answers with a fixed map."""

    def __init__(self) -> None:
        self.scans: list = []

    def step(self, scan) -> StreamResult:
        self.scans.append(scan)
        result = stream_result()
        result.timings.update(fuse=1.0, features=2.0, predict=3.0)
        return result


class FakePublisher:
    def __init__(self) -> None:
        self.published: list[tuple[StreamResult, int]] = []

    def publish(self, result: StreamResult, stamp_ns: int) -> None:
        self.published.append((result, stamp_ns))


def xyz_cloud(stamp_s: float, points: np.ndarray):
    table = np.zeros(len(points), np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")]))
    table["x"], table["y"], table["z"] = np.asarray(points, np.float32).T
    msg = cloud_msg(table, [field("x", 0), field("y", 4), field("z", 8)])
    sec = int(stamp_s)
    msg.header.stamp = SimpleNamespace(sec=sec, nanosec=round((stamp_s - sec) * 1e9))
    return msg


def make_worker(now_s: float = 10.2):
    t_body_lidar = rigid(0.0, [0.5, 0.0, 1.0])
    odometry = OdometryBuffer()
    odometry.add(PoseSample(10 * 10**9, rigid(0.0, [0, 0, 0])))
    odometry.add(PoseSample(10 * 10**9 + 10**8, rigid(0.0, [1, 0, 0])))
    poses = OdometryPoses(odometry, t_body_lidar, tolerance_s=0.05)
    return worker_of(poses, now_s)


def worker_of(poses, now_s: float = 10.2):
    stream, publisher, stats = FakeStream(), FakePublisher(), NodeStats(10.0, poses.name)
    worker = ScanWorker(
        stream, LatestSlot(), poses, publisher, stats, WorkerSettings(), lambda: round(now_s * 1e9)
    )
    return worker, stream, publisher, stats


def test_the_worker_gives_a_scan_the_lidar_pose_and_publishes_at_its_stamp():
    worker, stream, publisher, stats = make_worker()
    points = [[1, 0, 0], [np.nan, 0, 0], [2, 1, 0]]
    assert worker.process(xyz_cloud(10.05, points)) is not None
    (scan,) = stream.scans
    assert scan.index == 0 and scan.points.shape == (2, 4)
    # T_WL = T_WB (x = 0.5, half-way) @ T_BL (x + 0.5, z + 1)
    np.testing.assert_allclose(scan.pose[:3, 3], [1.0, 0.0, 1.0], atol=1e-9)
    assert publisher.published[0][1] == scan.stamp_ns == 10_050_000_000
    summary = stats.summary()
    assert summary["counts"]["maps"] == 1 and summary["frames"] == 1
    assert summary["end_to_end"]["median_ms"] == pytest.approx(150.0)
    assert worker.stamps_s[0] == pytest.approx(10.05)


def test_the_worker_skips_and_counts_unreadable_and_unplaced_scans(caplog):
    worker, stream, publisher, stats = make_worker()
    bad = xyz_cloud(10.05, [[1, 0, 0]])
    bad.fields = bad.fields[:2]  # no z
    with caplog.at_level("WARNING", logger="terracld.ros2"):
        assert worker.process(bad) is None
        assert worker.process(xyz_cloud(10.05, [[np.nan, 0, 0]])) is None  # no finite point
        assert worker.process(xyz_cloud(10.12, [[1, 0, 0]])) is None  # after the newest pose
    counts = stats.summary()["counts"]
    assert (counts["bad_cloud"], counts["no_pose"], counts["maps"]) == (2, 1, 0)
    assert not stream.scans and not publisher.published
    assert any("no field 'z'" in r.getMessage() for r in caplog.records)
    assert any("after the scan" in r.getMessage() for r in caplog.records)


def test_the_worker_thread_runs_until_the_slot_closes_and_keeps_an_error():
    worker, stream, publisher, _ = make_worker()
    worker.start()
    worker.slot.put(xyz_cloud(10.05, [[1, 0, 0]]))
    deadline = time.monotonic() + 10
    while not publisher.published and time.monotonic() < deadline:
        time.sleep(0.01)
    worker.slot.close()
    worker.join(10)
    assert not worker.thread.is_alive() and len(publisher.published) == 1 and worker.error is None

    broken, stream, _, _ = make_worker()
    stream.step = lambda scan: 1 / 0
    broken.start()
    broken.slot.put(xyz_cloud(10.05, [[1, 0, 0]]))
    broken.join(10)
    assert isinstance(broken.error, ZeroDivisionError) and not broken.thread.is_alive()


def test_the_next_scans_pose_is_read_while_the_scan_before_is_stepped():
    odometry = make_worker()[0].poses
    asked: list[int] = []

    class AskedPoses:
        name = odometry.name

        def lidar_pose(self, stamp_ns, points):
            asked.append(stamp_ns)
            return odometry.lidar_pose(stamp_ns, points)

        def close(self) -> None:
            pass

    worker, stream, publisher, _ = worker_of(AskedPoses())
    stepping, release = threading.Event(), threading.Event()

    def step(scan):
        stepping.set()
        assert release.wait(10)
        return FakeStream.step(stream, scan)

    stream.step = step
    worker.start()
    worker.slot.put(xyz_cloud(10.05, [[1, 0, 0]]))
    assert stepping.wait(10)
    worker.slot.put(xyz_cloud(10.05, [[2, 0, 0]]))
    deadline = time.monotonic() + 10
    while len(asked) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(asked) == 2 and not publisher.published  # read ahead, the first still stepping
    worker.slot.close()  # the scan read ahead is still stepped
    release.set()
    worker.join(10)
    assert [s.index for s in stream.scans] == [0, 1] and len(publisher.published) == 2
    assert worker.error is None and not worker.reader.is_alive()


# -- KISS-ICP's poses, on the real KITTI scans --------------------------------------------------

KITTI_START_S = 1000.0  # s, the stamp of KITTI's scan 0 (times.txt counts from 0)
END_SHARE = 0.02  # end error / path length, as tests/test_odometry.py bounds KISS-ICP's own


@contextmanager
def kiss_worker(*sets: str):
    """A worker whose scans take KISS-ICP's poses, as ``terracld ros2 --odometry kiss-icp``,
    its registering process ended at the end of the block."""
    from conftest import KITTI_PRESET
    from terracld.config import load_config
    from terracld.ros2.run import scan_poses

    cfg = load_config(KITTI_PRESET, ["odometry.poses=kiss-icp", *sets])
    poses, odometry = scan_poses(cfg)
    try:
        assert odometry is None and poses.name == "KISS-ICP"
        yield worker_of(poses, now_s=KITTI_START_S + 10)
    finally:
        poses.close()


def kitti_clouds(sequence, change=lambda k, points: points):
    """PointCloud2 look-alikes of the KITTI scans, stamped as times.txt says."""
    stamps_s = KITTI_START_S + np.asarray(sequence.stamps) * 1e-9
    frames = sequence.frames(list(sequence.indices))
    return [
        xyz_cloud(t, change(k, f.points[:, :3]))
        for k, (t, f) in enumerate(zip(stamps_s, frames, strict=True))
    ]


def body_path(lidar_poses: np.ndarray, t_body_lidar: np.ndarray) -> np.ndarray:
    """``(S, 3)`` m, the body's positions in the world of ``lidar_poses: (S, 4, 4)`` T_WL."""
    return (lidar_poses @ np.linalg.inv(t_body_lidar))[:, :3, 3]  # T_WB = T_WL · T_BL⁻¹


class Sleeper:
    """A thread that sleeps 1 ms at a time, as an executor waits: the longest it was held up."""

    def __init__(self) -> None:
        self.gaps: list[float] = []  # s, each sleep's wall time
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run)

    def run(self) -> None:
        while not self.stop.is_set():
            tic = time.perf_counter()
            time.sleep(0.001)
            self.gaps.append(time.perf_counter() - tic)

    def __enter__(self) -> Sleeper:
        self.thread.start()
        return self

    def __exit__(self, *_) -> None:
        self.stop.set()
        self.thread.join()


@pytest.fixture(scope="module")
def kiss_run(kitti_sequence):
    """The KITTI scans through the worker with KISS-ICP: the LiDAR poses ``(S, 4, 4)`` T_WL,
    the stats, each scan's time in the worker (s) and the longest sleep of a thread beside it."""
    seconds = []
    with kiss_worker() as (worker, stream, _, stats), Sleeper() as sleeper:
        for msg in kitti_clouds(kitti_sequence):
            tic = time.perf_counter()
            assert worker.process(msg) is not None
            seconds.append(time.perf_counter() - tic)
    poses = np.stack([scan.pose for scan in stream.scans])
    return SimpleNamespace(poses=poses, stats=stats, seconds=seconds, held=max(sleeper.gaps))


def test_kiss_icp_poses_of_the_kitti_scans_follow_the_ground_truth(
    kiss_run, kitti_sequence, kitti_preset
):
    """Each scan's LiDAR pose is KISS-ICP's, in the world of the body frame at the first scan
    (the body's pose there the identity), within 2 % of the path from KITTI's own."""
    from terracld.odometry.path_error import path_errors

    poses, stats = kiss_run.poses, kiss_run.stats
    t_body_lidar = kitti_preset.vehicle.body_to_lidar()
    np.testing.assert_allclose(poses[0], t_body_lidar, atol=1e-9)
    truth = t_body_lidar @ np.linalg.inv(kitti_sequence.poses[0]) @ kitti_sequence.poses
    errors = path_errors(poses, truth)
    assert 6.5 < errors.length < 6.9 and errors.end <= END_SHARE * errors.length, errors
    off = np.linalg.norm(poses[:, :3, 3] - truth[:, :3, 3], axis=1)  # m, not re-anchored
    assert off.max() <= END_SHARE * errors.length, off
    summary = stats.summary()
    assert summary["counts"]["maps"] == len(poses) == 10 and summary["poses"] == "KISS-ICP"
    assert "poses from KISS-ICP" in stats.status_line()


def test_a_tilted_mounting_gives_the_level_mountings_body_path(kitti_sequence):
    """The same scans seen by a LiDAR pitched 0.2 rad and turned 0.5 rad on the body, with that
    mounting in ``vehicle.lidar_rpy``: the body's path is the level mounting's."""
    rpy = (0.0, 0.2, 0.5)
    tilt = Rotation.from_euler("xyz", rpy).as_matrix()  # R^{S S'}
    paths = []
    for sets, change in (
        ((), lambda k, p: p),
        ((f"vehicle.lidar_rpy={list(rpy)}",), lambda k, p: (p @ tilt).astype(np.float32)),
    ):
        with kiss_worker("odometry.correct_kitti=false", *sets) as (worker, stream, _, _):
            for msg in kitti_clouds(kitti_sequence, change):
                assert worker.process(msg) is not None
        lidar_poses = np.stack([s.pose for s in stream.scans])  # (S, 4, 4) T_WL
        paths.append(body_path(lidar_poses, worker.poses.t_body_lidar))
    level, tilted = paths
    assert np.linalg.norm(level[-1]) > 6.5 and np.abs(level[:, 2]).max() < 0.15
    assert np.abs(tilted - level).max() < 0.05, np.abs(tilted - level).max()  # m


def _few(k: int, points: np.ndarray) -> np.ndarray:
    return points[:10]


def _moved(k: int, points: np.ndarray) -> np.ndarray:
    return points + np.float32([5.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("change", "said"),
    [(_few, "fewer than the 300"), (_moved, r"odometry\.(max_speed|max_accel)|voxels the scan")],
)
def test_a_scan_kiss_icp_refuses_is_one_warning_line_and_skipped(
    kiss_run, kitti_sequence, caplog, change, said
):
    """Scan 5 replaced by one KISS-ICP cannot register: one warning line naming its stamp and
    the check, no map; the next scan gets the pose it gets without it."""
    clouds = kitti_clouds(kitti_sequence)
    bad = kitti_clouds(kitti_sequence, change)[5]
    bad.header.stamp = SimpleNamespace(sec=int(KITTI_START_S), nanosec=466_000_000)  # 4 < it < 5
    with (
        kiss_worker() as (worker, stream, publisher, stats),
        caplog.at_level("WARNING", logger="terracld.ros2"),
    ):
        for msg in clouds[:5]:
            worker.process(msg)
        assert worker.process(bad) is None
        lines = [r.getMessage() for r in caplog.records]
        for msg in clouds[5:]:
            assert worker.process(msg) is not None
    assert len(lines) == 1 and "\n" not in lines[0], lines
    assert "scan at 1000.466 s skipped: KISS-ICP cannot register it" in lines[0]
    assert re.search(said, lines[0]), lines[0]
    assert 1_000_466_000_000 not in [stamp for _, stamp in publisher.published]
    assert stats.summary()["counts"]["no_pose"] == 1 and len(stream.scans) == 10
    np.testing.assert_array_equal(np.stack([s.pose for s in stream.scans]), kiss_run.poses)


def test_registering_leaves_the_executor_thread_free(kiss_run):
    """KISS-ICP registers in a process of its own: a thread of the node's process is never
    held up for half a scan's registration (in the node's process its C++ holds the lock)."""
    median = float(np.median(kiss_run.seconds))  # s
    assert kiss_run.held < 0.5 * median, f"held {kiss_run.held:.3f} s, a scan {median:.3f} s"


def test_a_failure_in_kiss_icps_process_is_one_line_not_a_traceback(capfd):
    from terracld.config import TerraConfig
    from terracld.errors import TerraError
    from terracld.odometry.run import odometry_kwargs
    from terracld.ros2.kiss_poses import KissProcess

    poses = KissProcess(odometry_kwargs(TerraConfig()), np.eye(4), rate=10.0)
    try:
        with pytest.raises(TerraError, match="KISS-ICP failed: ") as caught:
            poses.lidar_pose(0, np.zeros((500, 2), np.float32))  # no z: not a scan
    finally:
        poses.close()
    assert "\n" not in str(caught.value) and "Traceback" not in capfd.readouterr().err


def test_an_unknown_odometry_source_is_one_line(capsys, tmp_path):
    from test_faults import cli, one_line_error

    args = ["ros2", "--model", tmp_path / "model.pt", "--odometry", "wheels"]
    one_line_error(cli(capsys, *args), "--odometry", "'wheels' is not one of recorded, kiss-icp")


def test_the_pure_modules_import_no_ros():
    import subprocess

    modules = ["cloud", "poses", "slot", "stats", "maps", "worker", "run", "kiss_poses"]
    code = (
        "import sys\n"
        + "".join(f"import terracld.ros2.{m}\n" for m in modules)
        + "assert not [m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'sensor_msgs', 'nav_msgs')], sorted(sys.modules)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_remapping_rules_become_ros_arguments_and_a_bad_rule_is_refused() -> None:
    from terracld.errors import ConfigError
    from terracld.ros2.run import ros_arguments

    assert ros_arguments([]) == []
    rules = ["/points:=/ouster/points", "/odom:=/wheel/odom"]
    assert ros_arguments(rules) == ["--ros-args", "-r", rules[0], "-r", rules[1]]
    for bad in ("/points=/x", ":=/x", "/points:="):
        with pytest.raises(ConfigError, match="FROM:=TO"):
            ros_arguments([bad])


def test_remapping_rules_rename_each_topic_of_the_node() -> None:
    """The node's four topics are constants; ``--remap FROM:=TO`` renames each, as in ROS, and a
    rule rcl cannot parse is one ConfigError naming it."""
    rclpy = pytest.importorskip("rclpy", reason="the ROS 2 wheels (the ros2 extra) are absent")
    from terracld.config import TerraConfig
    from terracld.errors import ConfigError
    from terracld.ros2.node import LEVELS_TOPIC, ODOM_TOPIC, POINTS_TOPIC, TERRAIN_TOPIC, TerraNode
    from terracld.ros2.poses import OdometryBuffer
    from terracld.ros2.run import check_remaps, ros_arguments
    from terracld.ros2.slot import LatestSlot
    from terracld.ros2.stats import NodeStats, Throttle

    rules = [f"{t}:=/robot{t}" for t in (POINTS_TOPIC, ODOM_TOPIC, LEVELS_TOPIC, TERRAIN_TOPIC)]
    check_remaps(rules)
    context = rclpy.Context()
    rclpy.init(args=ros_arguments(rules), context=context)
    try:
        stats, warnings = NodeStats(10.0), Throttle(5.0)
        node = TerraNode(TerraConfig(), LatestSlot(), OdometryBuffer(), stats, warnings, context)
        want = "/robot/points and /robot/odom in, /robot/terracld/levels and "
        assert node.topics == want + "/robot/terracld/terrain out"
        assert "poses from /robot/odom" in stats.status_line()
        node.destroy()
    finally:
        rclpy.shutdown(context=context)
    with pytest.raises(ConfigError, match=r"^--remap '/points:=bad name': ROS cannot parse it"):
        check_remaps(["/points:=bad name"])

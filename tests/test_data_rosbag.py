"""ROS 1 bags, ROS 2 bags and MCAP files written by the tests, read like RELLIS-3D folders."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from terracld.config import VehicleConfig
from terracld.data import open_dataset
from terracld.data.base import detect_reader
from terracld.data.poses import write_poses
from terracld.data.rosbag import BagOptions, interpolate_poses
from terracld.errors import InputError

N_SCANS, N_POINTS = 4, 64
SCAN_NS = 100_000_000  # 10 Hz


def scans(seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(N_SCANS):
        pts = rng.normal(size=(N_POINTS, 4)).astype(np.float32)
        pts[::8, :3] = np.nan  # organised cloud: no-return rows are NaN
        out.append(pts)
    return out


def body_pose(t_ns: float) -> np.ndarray:
    """The truth: driving along x at 2 m/s while yawing at 0.5 rad/s."""
    t = t_ns / 1e9
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("z", 0.5 * t).as_matrix()
    pose[:3, 3] = [2.0 * t, 0.1 * t, 0.0]
    return pose


def _messages(ts, pts: np.ndarray, stamp_ns: int, odom_ns: int):
    t = ts.types
    header_type = t["std_msgs/msg/Header"]
    ros1 = "seq" in header_type.__dataclass_fields__

    def header(**kw):
        return header_type(seq=0, **kw) if ros1 else header_type(**kw)

    time = t["builtin_interfaces/msg/Time"]
    field = t["sensor_msgs/msg/PointField"]
    fields = [
        field(name=n, offset=4 * i, datatype=7, count=1)
        for i, n in enumerate(("x", "y", "z", "intensity"))
    ]
    stamp = time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    cloud = t["sensor_msgs/msg/PointCloud2"](
        header=header(stamp=stamp, frame_id="os1_lidar"),
        height=8,
        width=N_POINTS // 8,
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * N_POINTS // 8,
        data=pts.view(np.uint8).ravel(),
        is_dense=False,
    )
    pose = body_pose(odom_ns)
    q = Rotation.from_matrix(pose[:3, :3]).as_quat()
    geo = t
    odom = t["nav_msgs/msg/Odometry"](
        header=header(stamp=time(sec=odom_ns // 10**9, nanosec=odom_ns % 10**9), frame_id="odom"),
        child_frame_id="base_link",
        pose=geo["geometry_msgs/msg/PoseWithCovariance"](
            pose=geo["geometry_msgs/msg/Pose"](
                position=geo["geometry_msgs/msg/Point"](x=pose[0, 3], y=pose[1, 3], z=pose[2, 3]),
                orientation=geo["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
            covariance=np.zeros(36),
        ),
        twist=geo["geometry_msgs/msg/TwistWithCovariance"](
            twist=geo["geometry_msgs/msg/Twist"](
                linear=geo["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
                angular=geo["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
            ),
            covariance=np.zeros(36),
        ),
    )
    return cloud, odom


def write_bag(
    path: Path, kind: str, odometry: int = 16, nan_at: int | None = None, scan_start: float = 1.05
) -> Path:
    """A recording of ``scans()`` at 10 Hz from ``scan_start`` s with ``odometry`` messages at
    25 Hz from t = 1.0 s (16: to 1.6 s, past the last scan at 1.35 s); odometry message
    ``nan_at`` holds a NaN position."""
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        ts = get_typestore(Stores.ROS1_NOETIC)
        writer = Writer(path)
        serialize = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        ts = get_typestore(Stores.ROS2_HUMBLE)
        plugin = StoragePlugin.MCAP if kind in ("mcap", "ros2-mcap") else StoragePlugin.SQLITE3
        writer = Writer(path, version=8, storage_plugin=plugin)
        serialize = ts.serialize_cdr
    cloud_type, odom_type = "sensor_msgs/msg/PointCloud2", "nav_msgs/msg/Odometry"
    with writer:
        c_scan = writer.add_connection("/os1/points", cloud_type, typestore=ts)
        c_odom = writer.add_connection("/odom", odom_type, typestore=ts)
        start = 10**9
        for k in range(0, odometry):  # odometry from t = 1.0 s, every 40 ms
            odom_ns = start + k * 40_000_000
            _, odom = _messages(ts, scans()[0], start, odom_ns)
            if k == nan_at:
                odom.pose.pose.position.x = float("nan")
            writer.write(c_odom, odom_ns, serialize(odom, odom_type))
        for i, pts in enumerate(scans()):
            stamp = round(scan_start * 1e9) + i * SCAN_NS
            cloud, _ = _messages(ts, pts, stamp, stamp)
            writer.write(c_scan, stamp, serialize(cloud, cloud_type))
    if kind == "mcap":  # a bare MCAP file, without the ROS 2 folder around it
        return next(path.glob("*.mcap"))
    return path


def write_rellis_twin(root: Path, vehicle: VehicleConfig) -> Path:
    seq = root / "00000"
    (seq / "os1_cloud_node_kitti_bin").mkdir(parents=True)
    poses = []
    for i, pts in enumerate(scans()):
        rows = pts.copy()
        rows[~np.isfinite(rows[:, :3]).all(axis=1)] = 0.0
        rows.tofile(seq / "os1_cloud_node_kitti_bin" / f"{i:06d}.bin")
        poses.append(body_pose(10**9 + 50_000_000 + i * SCAN_NS) @ vehicle.body_to_lidar())
    write_poses(seq / "poses.txt", np.stack(poses))
    return root


@pytest.mark.parametrize("kind", ["ros1", "ros2-sqlite", "ros2-mcap", "mcap"])
def test_a_bag_gives_the_same_frames_as_the_rellis_layout(tmp_path: Path, kind: str):
    vehicle = VehicleConfig()
    name = "drive.bag" if kind == "ros1" else "drive"
    bag = write_bag(tmp_path / name, kind)
    assert detect_reader(bag) == "rosbag"
    options = BagOptions(body_to_lidar=vehicle.body_to_lidar())
    bag_seq = open_dataset(bag, options=options).sequence(open_dataset(bag).sequences()[0])
    rellis = open_dataset(write_rellis_twin(tmp_path / "rellis", vehicle)).sequence("00000")
    assert bag_seq.indices == rellis.indices == list(range(N_SCANS))
    for a, b in zip(bag_seq.frames(), rellis.frames(), strict=True):
        assert a.index == b.index
        np.testing.assert_array_equal(a.points, b.points)
        assert (a.n_raw, a.n_padding) == (b.n_raw, b.n_padding) == (N_POINTS, N_POINTS // 8)
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-6)
    assert [f.index for f in bag_seq.frames("1,3")] == [1, 3]


def test_tf_pose_source(tmp_path: Path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    bag = tmp_path / "tfbag"
    with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        c_scan = writer.add_connection("/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
        c_tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        for k in range(3):
            stamp = 10**9 + k * SCAN_NS
            pose = body_pose(stamp)
            q = Rotation.from_matrix(pose[:3, :3]).as_quat()
            tf = t["geometry_msgs/msg/TransformStamped"](
                header=t["std_msgs/msg/Header"](
                    stamp=t["builtin_interfaces/msg/Time"](sec=1, nanosec=k * SCAN_NS),
                    frame_id="map",
                ),
                child_frame_id="base_link",
                transform=t["geometry_msgs/msg/Transform"](
                    translation=t["geometry_msgs/msg/Vector3"](x=pose[0, 3], y=pose[1, 3], z=0.0),
                    rotation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
            msg = t["tf2_msgs/msg/TFMessage"](transforms=[tf])
            writer.write(c_tf, stamp, ts.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
            cloud, _ = _messages(ts, scans()[k], stamp + 5 * 10**7 if k < 2 else stamp, stamp)
            writer.write(c_scan, stamp, ts.serialize_cdr(cloud, "sensor_msgs/msg/PointCloud2"))
    seq = open_dataset(bag, options=BagOptions(pose_source="tf", tf_parent="map")).sequence("tfbag")
    np.testing.assert_allclose(seq.frame(1).pose, body_pose(10**9 + SCAN_NS), atol=1e-9)
    with pytest.raises(InputError, match="no /tf transform odom -> base_link"):
        open_dataset(bag, options=BagOptions(pose_source="tf")).sequence("tfbag")


def test_interpolation_is_linear_and_spherical():
    times = np.array([0.0, 1.0])
    poses = np.stack([body_pose(0), body_pose(1e9)])
    out, gap = interpolate_poses(times, poses, np.array([0.5, 2.0]))
    np.testing.assert_allclose(out[0, :3, 3], [1.0, 0.05, 0.0])
    np.testing.assert_allclose(out[0, :3, :3], Rotation.from_euler("z", 0.25).as_matrix())
    assert gap.tolist() == [0.0, 1.0]


def test_wrong_topic_and_no_poses(tmp_path: Path):
    bag = write_bag(tmp_path / "drive", "ros2-mcap")
    with pytest.raises(InputError, match="has no topic '/velodyne_points'"):
        open_dataset(bag, options=BagOptions(scan_topic="/velodyne_points")).sequence("drive")
    with pytest.raises(InputError, match="is nav_msgs/msg/Odometry, not a PointCloud2"):
        open_dataset(bag, options=BagOptions(scan_topic="/odom")).sequence("drive")
    (tmp_path / "junk.bag").write_bytes(b"not a bag at all")
    with pytest.raises(InputError, match=r"junk\.bag: not a readable ROS bag"):
        open_dataset(tmp_path / "junk.bag").sequence("junk")


def test_scans_outside_the_pose_span_take_the_nearest_pose_up_to_a_limit(tmp_path: Path, caplog):
    from terracld.data.rosbag import POSE_GAP_LIMIT_S

    covered = open_dataset(write_bag(tmp_path / "drive", "ros2-sqlite")).sequence("drive")
    assert covered.pose_ok.all()  # odometry spans 1.0-1.6 s, scans 1.05-1.35 s
    # Odometry from 1.0 s to 1.28 s (8 messages): the scan at 1.35 s lies 0.07 s past its end,
    # more than one pose interval (0.04 s) and less than the limit: the nearest pose, a warning.
    short = write_bag(tmp_path / "short", "ros2-sqlite", odometry=8)
    with caplog.at_level("WARNING"):
        seq = open_dataset(short).sequence("short")
    assert seq.pose_ok.all()
    assert "1 scan(s) lie up to 0.07 s outside the pose messages' time span" in caplog.text
    np.testing.assert_allclose(seq.poses[2], covered.poses[2], atol=1e-9)  # inside: the same
    # Scans from 1.5 s: the last, at 1.8 s, lies 0.52 s past the poses: refused when read.
    far = open_dataset(write_bag(tmp_path / "far", "ros2-sqlite", odometry=8, scan_start=1.5))
    seq = far.sequence("far")
    assert seq.pose_gap[3] > POSE_GAP_LIMIT_S and seq.pose_ok.tolist() == [True] * 3 + [False]
    assert seq.frame(2).pose is not None
    for read in (lambda: seq.frame(3), seq.require_poses):
        with pytest.raises(
            InputError, match=r"scan 3 lies outside the pose messages. time span by 0\.52 s"
        ):
            read()


def test_convert_and_info_accept_a_bag(tmp_path: Path):

    bag = write_bag(tmp_path / "drive", "ros2-mcap")
    from conftest import run_terracld

    info = run_terracld("info", bag, "-q")
    assert info.returncode == 0, info.stderr
    assert "drive" in info.stdout and "route" in info.stdout
    out = tmp_path / "as-rellis"
    conv = run_terracld("convert", bag, "--out", out, "-q")
    assert conv.returncode == 0, conv.stderr
    converted = open_dataset(out).sequence("00000")
    assert converted.indices == list(range(N_SCANS))
    np.testing.assert_allclose(converted.poses[0], np.eye(4), atol=1e-9)  # relative to scan 0
    bag_seq = open_dataset(bag).sequence("drive")
    rel = np.linalg.inv(bag_seq.poses[0]) @ bag_seq.poses
    np.testing.assert_allclose(converted.poses, rel, atol=1e-6)
    np.testing.assert_array_equal(converted.frame(2).points, bag_seq.frame(2).points)

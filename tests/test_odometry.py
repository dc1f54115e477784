"""``terracld odometry``: KISS-ICP's poses from the LiDAR alone.

On the ten real KITTI scans of ../shared/data/kitti-odometry-00 (skipped, with the reason,
where they are absent) the estimated path follows KITTI's ground truth, both as the reader's
LiDAR poses with the first scan as the identity; the poses file the command writes is read back
by the sequence's reader; a scan KISS-ICP cannot register stops it with one line naming the
frame, and nothing is written. The checks themselves run on made-up numbers everywhere.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from conftest import straight_poses, write_rellis_sequence
from terracld.config import TerraConfig
from terracld.data.factory import open_from_config
from terracld.data.poses import read_poses
from terracld.data.semantickitti import read_velo_to_cam
from terracld.errors import InputError
from terracld.odometry.checks import (
    ScanRejected,
    accel_problem,
    overlap_problem,
    overlap_share,
    step_problem,
    voxel_keys,
)
from terracld.odometry.kiss import KissOdometry
from terracld.odometry.path_error import path_errors
from terracld.odometry.poses_file import write_odometry_poses
from terracld.odometry.run import odometry_kwargs, run_odometry, scan_periods
from test_faults import cli, one_line_error

REPO = Path(__file__).resolve().parents[1]
KITTI = REPO.parent / "shared" / "data" / "kitti-odometry-00"
KITTI_PRESET = REPO / "configs" / "kitti.yaml"
END_SHARE = 0.02  # end error / path length: KISS-ICP's KITTI drift is ~0.5 %; ten scans of
# 0.74 m leave the scans' skew (no per-point times, 7.5 m/s) in it, ~1.3 % here
LARGEST_SHARE = 0.02  # the largest error anywhere on the path, same share: the error grows
CALIB_TR = (  # KITTI's Tr (velodyne -> camera 0) of sequences 00-02
    "Tr: 4.276802385584e-04 -9.999672484946e-01 -8.084491683471e-03 -1.198459927713e-02 "
    "-7.210626507497e-03 8.081198471645e-03 -9.999413164504e-01 -5.403984729748e-02 "
    "9.999738645903e-01 4.859485810390e-04 -7.206933692422e-03 -2.921968648686e-01\n"
)


@pytest.fixture(scope="module")
def preset(kitti_preset):
    return kitti_preset


@pytest.fixture(scope="module")
def sequence(kitti_sequence):
    return kitti_sequence


@pytest.fixture(scope="module")
def estimate(sequence, preset: TerraConfig):
    return run_odometry(sequence, odometry_kwargs(preset), preset.stream.rate)


def test_the_path_follows_kittis_ground_truth(sequence, estimate) -> None:
    assert np.allclose(estimate.poses[0], np.eye(4))
    assert np.allclose(sequence.poses[0], np.eye(4), atol=1e-6)  # the reader's: Tr⁻¹ · I · Tr
    errors = path_errors(estimate.poses, sequence.poses)
    assert 6.5 < errors.length < 6.9  # m, docs/real-data.md: 6.69 m
    assert errors.end <= END_SHARE * errors.length, errors
    assert errors.largest <= LARGEST_SHARE * errors.length, errors


def test_the_cli_writes_poses_the_reader_reads_back(
    tmp_path: Path, capsys, kitti: Path, preset: TerraConfig, estimate
) -> None:
    out = tmp_path / "odometry" / "poses.txt"
    args = ["odometry", kitti, "--seq", "00", "--config", KITTI_PRESET, "--out", out]
    code, _, err = cli(capsys, *args)
    assert code == 0, err
    (line,) = [text for text in err.splitlines() if text.strip()]
    found = re.search(r"end error ([0-9.]+) m \(([0-9.]+) % of the path\)", line)
    assert found and float(found[2]) <= 100 * END_SHARE, line
    assert line.endswith(f"wrote {out}")
    # the file holds KITTI's camera poses; in a SemanticKITTI sequence the reader gives the
    # LiDAR's back
    seq = tmp_path / "data" / "sequences" / "00"
    seq.mkdir(parents=True)
    (seq / "velodyne").symlink_to(kitti / "sequences" / "00" / "velodyne")
    (seq / "calib.txt").write_bytes((kitti / "sequences" / "00" / "calib.txt").read_bytes())
    (seq / "poses.txt").write_bytes(out.read_bytes())
    back = open_from_config(tmp_path / "data", preset.data).sequence("00")
    assert np.allclose(back.poses, estimate.poses, atol=1e-6)
    tr = read_velo_to_cam(seq / "calib.txt")
    assert np.allclose(read_poses(out), tr @ estimate.poses @ np.linalg.inv(tr), atol=1e-6)


def test_the_cli_refuses_to_write_over_the_recorded_poses(capsys, kitti: Path) -> None:
    own = kitti / "sequences" / "00" / "poses.txt"
    result = cli(capsys, "odometry", kitti, "--seq", "00", "--out", own)
    one_line_error(result, own, "is the sequence's own poses file")


def _shifted(offset: tuple[float, float, float]):
    def change(points: np.ndarray) -> np.ndarray:
        moved = points.copy()
        moved[:, :3] += np.asarray(offset, dtype=np.float32)
        return moved

    return change


BAD_SCANS = {  # a change to frame 5 -> what the check that refuses it says
    "ten points": (lambda points: points[:10], "fewer than the 300 it needs"),
    "shifted 50 m along the street": (_shifted((50.0, 0.0, 0.0)), None),
    "shifted 50 m across the street": (_shifted((0.0, 50.0, 0.0)), None),
    "shifted 50 m up": (_shifted((0.0, 0.0, 50.0)), None),
    "shifted 5 m back, registered there": (_shifted((5.0, 0.0, 0.0)), "odometry.max_accel"),
}


@pytest.mark.parametrize("case", list(BAD_SCANS))
def test_a_scan_kiss_icp_cannot_register_is_one_line_naming_it(
    tmp_path: Path, capsys, kitti: Path, case: str
) -> None:
    change, said = BAD_SCANS[case]
    source = kitti / "sequences" / "00"
    seq = tmp_path / "data" / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    for name in ("calib.txt", "times.txt"):
        (seq / name).write_bytes((source / name).read_bytes())
    for i in range(5):
        (seq / "velodyne" / f"{i:06d}.bin").symlink_to(source / "velodyne" / f"{i:06d}.bin")
    points = np.fromfile(source / "velodyne" / "000005.bin", dtype=np.float32).reshape(-1, 4)
    bad = seq / "velodyne" / "000005.bin"
    change(points).tofile(bad)
    out = tmp_path / "out" / "poses.txt"
    args = ["odometry", tmp_path / "data", "--seq", "00", "--config", KITTI_PRESET]
    line = one_line_error(cli(capsys, *args, "--out", out), bad, "cannot register frame 5")
    assert re.search(said or r"odometry\.(max_speed|max_accel)|voxels the scan", line), line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", ["ten points", "shifted 5 m back, registered there"])
def test_a_refused_scan_leaves_the_odometry_as_it_was(sequence, preset, case: str) -> None:
    """After a refused scan the next one gets the pose it gets without the refused one."""
    change, _ = BAD_SCANS[case]
    scans = [sequence.frame(i).points for i in range(7)]
    kwargs = odometry_kwargs(preset)
    clean, refused = KissOdometry(**kwargs), KissOdometry(**kwargs)
    for points in scans[:6]:
        clean.register(points, 0.1)
        refused.register(points, 0.1)
    with pytest.raises(ScanRejected):
        refused.register(change(scans[6]), 0.1)
    np.testing.assert_array_equal(refused.register(scans[6], 0.1), clean.register(scans[6], 0.1))


def test_a_scan_of_a_few_points_stops_at_frame_0(tmp_path: Path, capsys) -> None:
    write_rellis_sequence(tmp_path / "data", n_points=100)
    out = tmp_path / "out" / "poses.txt"
    result = cli(capsys, "odometry", tmp_path / "data", "--seq", "00000", "--out", out)
    bad = tmp_path / "data" / "00000" / "os1_cloud_node_kitti_bin" / "000000.bin"
    line = one_line_error(result, bad, "cannot register frame 0")
    assert "fewer than the 300 it needs to fix six degrees of freedom" in line
    assert not (tmp_path / "out").exists()


def test_frames_with_gaps_are_refused(tmp_path: Path) -> None:
    seq_dir = write_rellis_sequence(tmp_path / "data", n_frames=3)
    (seq_dir / "os1_cloud_node_kitti_bin" / "000001.bin").unlink()
    (seq_dir / "os1_cloud_node_semantickitti_label_id" / "000001.label").unlink()
    cfg = TerraConfig()
    sequence = open_from_config(tmp_path / "data", cfg.data).sequence("00000")
    with pytest.raises(InputError, match="odometry needs frames 0 … S−1"):
        run_odometry(sequence, odometry_kwargs(cfg), cfg.stream.rate)


def test_the_poses_file_of_a_semantickitti_sequence_reads_back(tmp_path: Path) -> None:
    seq = tmp_path / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    np.ones((4, 4), np.float32).tofile(seq / "velodyne" / "000000.bin")
    np.ones((4, 4), np.float32).tofile(seq / "velodyne" / "000001.bin")
    (seq / "calib.txt").write_text(CALIB_TR)
    poses = straight_poses(2)
    poses[1, :3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    write_odometry_poses(seq / "poses.txt", poses, "semantickitti", seq)
    back = open_from_config(tmp_path, TerraConfig().data).sequence("00")
    assert np.allclose(back.poses, poses, atol=1e-8)
    assert not np.allclose(read_poses(seq / "poses.txt"), poses, atol=1e-3)  # camera's poses
    write_odometry_poses(seq / "lidar.txt", poses, "rellis3d", seq)  # LiDAR poses as they are
    assert np.allclose(read_poses(seq / "lidar.txt"), poses, atol=1e-8)


def test_a_step_past_top_speed_is_a_jump() -> None:
    assert step_problem(0.74, 0.1, max_speed=5.0) is None  # 7.4 m/s within 5 m/s × 1.5
    problem = step_problem(0.8, 0.1, max_speed=5.0)
    assert problem and "8.0 m/s" in problem and "odometry.max_speed" in problem


def test_a_change_of_velocity_past_max_accel_is_a_jump() -> None:
    v = np.array([7.0, 0.0, 0.0])  # m/s
    assert accel_problem(v + np.array([0.5, 0.0, 0.0]), v, 0.1, max_accel=50.0) is None  # 5 m/s²
    problem = accel_problem(v - np.array([48.0, 0.0, 0.0]), v, 0.1, max_accel=50.0)
    assert problem and "480 m/s²" in problem and "odometry.max_accel" in problem


def test_overlap_is_the_share_of_points_on_the_voxels_seen_before() -> None:
    seen = voxel_keys(np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [-0.5, -0.5, 0.5]]), 1.0)
    query = np.array([[0.9, 0.1, 0.2], [1.1, 0.9, 0.9], [2.5, 0.5, 0.5], [-0.1, -0.9, 0.0]])
    assert overlap_share(query, seen, 1.0) == pytest.approx(0.75)
    assert overlap_share(query + 50.0, seen, 1.0) == 0.0
    assert overlap_problem(0.75, 0.3) is None
    assert "(at least 30 %)" in (overlap_problem(0.1, 0.3) or "")


def test_scan_periods_come_from_the_stamps_where_they_rise() -> None:
    stamps = np.array([0, 100_000_000, 100_000_000, 300_000_000])  # ns
    assert np.allclose(scan_periods(stamps, 4, 10.0), [0.1, 0.1, 0.1, 0.2])
    assert np.allclose(scan_periods(None, 3, 20.0), [0.05, 0.05, 0.05])


def test_path_errors_compare_in_the_frame_of_the_first_pose() -> None:
    reference = straight_poses(5)
    estimate = reference.copy()
    estimate[:, 0, 3] *= 1.01  # 1 % long
    turned = np.eye(4)
    turned[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    turned[:3, 3] = [3.0, 4.0, 5.0]
    errors = path_errors(turned @ estimate, reference)  # another world frame, same path
    assert errors.share(errors.end) == pytest.approx(0.01)
    assert errors.largest == pytest.approx(errors.end) and errors.largest_at == 4


@pytest.mark.parametrize("deskew", [True, False])
def test_per_point_times_deskew_a_scan_only_when_asked(
    sequence, preset: TerraConfig, deskew: bool
) -> None:
    kwargs = {**odometry_kwargs(preset), "deskew": deskew}
    scans = [sequence.frame(i).points for i in range(3)]
    plain, timed = KissOdometry(**kwargs), KissOdometry(**kwargs)
    for points in scans:
        pose = plain.register(points, 0.1)
        azimuth = np.arctan2(points[:, 1], points[:, 0])  # rad, as a spinning LiDAR's clock
        pose_timed = timed.register(points, 0.1, times=azimuth)
    moved = np.linalg.norm(pose[:3, 3] - pose_timed[:3, 3])  # m
    assert (moved > 1e-3) if deskew else (moved == 0.0), moved


def test_a_recording_without_poses_trains_on_kiss_icps(tmp_path: Path, kitti: Path) -> None:
    """``odometry.poses=kiss-icp``: the KITTI scans without their ``poses.txt`` train end to end
    on KISS-ICP's poses, and the output says they are estimated; without the setting the same
    recording is refused for want of poses."""
    import subprocess

    from terracld.experiment.benchmark import QUICK

    seq = tmp_path / "data" / "sequences" / "00"
    seq.mkdir(parents=True)
    (seq / "velodyne").symlink_to(kitti / "sequences" / "00" / "velodyne")
    (seq / "calib.txt").write_bytes((kitti / "sequences" / "00" / "calib.txt").read_bytes())
    sets = [a for s in [*QUICK.overrides, "distill.with_training=false"] for a in ("--set", s)]

    def train(out: Path, *extra: str) -> subprocess.CompletedProcess:
        args = ["train", tmp_path / "data", "--seq", "00", "--out", out, "-q"]
        from conftest import run_terracld

        return run_terracld(*args, "--config", KITTI_PRESET, *sets, *extra)

    refused = train(tmp_path / "without")
    assert refused.returncode != 0 and "poses" in refused.stderr
    estimated = train(tmp_path / "run", "--set", "odometry.poses=kiss-icp")
    assert estimated.returncode == 0, estimated.stderr
    assert "KISS-ICP's, estimated from its 10 scans" in estimated.stderr
    assert (tmp_path / "run" / "model.pt").is_file()

"""Readers: the RELLIS-3D and SemanticKITTI layouts, streaming, and every bad-input case."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from conftest import straight_poses, write_rellis_sequence
from terracld.data import open_dataset
from terracld.data.poses import read_poses, route_length, write_poses
from terracld.data.summary import summarise_sequence
from terracld.errors import InputError, TerraError


def test_rellis_frames_carry_points_labels_pose_index(tmp_path: Path):
    write_rellis_sequence(tmp_path, n_frames=3, n_points=100)
    seq = open_dataset(tmp_path).sequence("00000")
    assert seq.indices == [0, 1, 2] and seq.has_labels
    frame = seq.frame(2)
    assert frame.index == 2
    assert frame.points.dtype == np.float32 and frame.points.shape == (75, 4)  # 25 padding rows
    assert (frame.n_raw, frame.n_padding, frame.n_nonfinite) == (100, 25, 0)
    assert frame.labels.shape == (75,)
    assert set(np.unique(frame.labels)) == {3, 4}  # instance bits stripped, void padding dropped
    assert frame.pose.dtype == np.float64 and frame.pose[0, 3] == pytest.approx(1.0)


def test_keep_padding_keeps_the_void_rows(tmp_path: Path):
    write_rellis_sequence(tmp_path, n_points=100)
    frame = open_dataset(tmp_path, keep_padding=True).sequence("00000").frame(0)
    assert frame.points.shape == (100, 4) and (frame.labels == 0).sum() == 25


def test_frames_stream_one_at_a_time(tmp_path: Path):
    write_rellis_sequence(tmp_path, n_frames=5)
    frames = open_dataset(tmp_path).sequence("00000").frames("1:5:2")
    assert not isinstance(frames, list)
    assert [f.index for f in frames] == [1, 3]


def test_sequence_folder_as_root(tmp_path: Path):
    seq_dir = write_rellis_sequence(tmp_path, name="00004")
    assert open_dataset(seq_dir).sequences() == ["00004"]


def test_sequence_without_poses(tmp_path: Path):
    write_rellis_sequence(tmp_path, poses=None)
    seq = open_dataset(tmp_path).sequence("00000")
    assert seq.poses is None and seq.frame(0).pose is None
    with pytest.raises(InputError, match=r"poses.txt: missing"):
        seq.require_poses()


def test_truncated_scan_is_an_error_naming_the_file(tmp_path: Path):
    seq = write_rellis_sequence(tmp_path)
    scan = seq / "os1_cloud_node_kitti_bin" / "000001.bin"
    scan.write_bytes(scan.read_bytes()[:-3])
    with pytest.raises(InputError, match=r"000001\.bin: size 1597 bytes is not a multiple of 16"):
        open_dataset(tmp_path).sequence("00000").frame(1)


def test_label_count_must_match_point_count(tmp_path: Path):
    seq = write_rellis_sequence(tmp_path)
    label = seq / "os1_cloud_node_semantickitti_label_id" / "000000.label"
    label.write_bytes(label.read_bytes()[:-8])
    with pytest.raises(InputError, match=r"000000\.label: holds 98 labels but its scan has 100"):
        open_dataset(tmp_path).sequence("00000").frame(0)


def test_missing_label_file_in_a_labelled_sequence(tmp_path: Path):
    seq = write_rellis_sequence(tmp_path)
    (seq / "os1_cloud_node_semantickitti_label_id" / "000002.label").unlink()
    with pytest.raises(InputError, match=r"000002\.label: label file not found"):
        open_dataset(tmp_path).sequence("00000").frame(2)


def test_nan_and_inf_points_are_dropped_counted_and_warned(tmp_path: Path, caplog):
    seq = write_rellis_sequence(tmp_path, n_points=100)
    scan = seq / "os1_cloud_node_kitti_bin" / "000000.bin"
    pts = np.fromfile(scan, dtype=np.float32).reshape(-1, 4)
    pts[2, 0], pts[3, 2], pts[5, 1] = np.nan, np.inf, -np.inf
    pts.tofile(scan)
    with caplog.at_level(logging.WARNING, logger="terracld.data"):
        frame = open_dataset(tmp_path).sequence("00000").frame(0)
    assert frame.n_nonfinite == 3 and np.isfinite(frame.points).all()
    assert len(frame.points) == 100 - 25 - 3 and len(frame.labels) == len(frame.points)
    assert "000000.bin: dropped 3 points with NaN or inf" in caplog.text


def test_short_poses_file(tmp_path: Path):
    write_rellis_sequence(tmp_path, n_frames=4, poses=straight_poses(3))
    with pytest.raises(InputError, match=r"poses.txt: has 3 poses but the sequence has frame 3"):
        open_dataset(tmp_path).sequence("00000")


def test_pose_that_is_not_rigid(tmp_path: Path):
    poses = straight_poses(3)
    poses[1, :3, :3] *= 1.5  # a scaling, not a rotation
    write_rellis_sequence(tmp_path, poses=poses)
    with pytest.raises(InputError, match=r"poses.txt: pose on line 2 is not a rigid transform"):
        open_dataset(tmp_path).sequence("00000")


def test_malformed_poses_file(tmp_path: Path):
    seq = write_rellis_sequence(tmp_path, poses=None)
    (seq / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(InputError, match="line 1 has 11 values"):
        open_dataset(tmp_path).sequence("00000")


def test_missing_folders(tmp_path: Path):
    with pytest.raises(InputError, match="dataset folder not found"):
        open_dataset(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no RELLIS-3D sequence here"):
        open_dataset(tmp_path / "empty")
    write_rellis_sequence(tmp_path / "ds")
    with pytest.raises(InputError, match="no such sequence; this dataset has 00000"):
        open_dataset(tmp_path / "ds").sequence("00001")


def test_empty_sequence(tmp_path: Path):
    (tmp_path / "00000" / "os1_cloud_node_kitti_bin").mkdir(parents=True)
    with pytest.raises(InputError, match="empty sequence"):
        open_dataset(tmp_path).sequence("00000")


def test_unknown_reader(tmp_path: Path):
    with pytest.raises(TerraError, match="unknown dataset reader 'kitti360'"):
        open_dataset(tmp_path, reader="kitti360")


def test_poses_round_trip_and_route_length(tmp_path: Path):
    poses = straight_poses(5, step=0.5)
    write_poses(tmp_path / "poses.txt", poses)
    np.testing.assert_allclose(read_poses(tmp_path / "poses.txt"), poses, atol=1e-9)
    assert route_length(poses) == pytest.approx(2.0)


def test_semantickitti_layout_turns_camera_poses_into_lidar_poses(tmp_path: Path):
    seq = tmp_path / "sequences" / "08"
    (seq / "velodyne").mkdir(parents=True)
    (seq / "labels").mkdir()
    pts = np.ones((10, 4), dtype=np.float32)
    pts.tofile(seq / "velodyne" / "000000.bin")
    np.full(10, 40, dtype=np.uint32).tofile(seq / "labels" / "000000.label")
    tr = np.eye(4)
    tr[:3, :3] = [[0, -1, 0], [0, 0, -1], [1, 0, 0]]  # velodyne -> camera axes
    tr[:3, 3] = [0.1, -0.2, 0.3]
    (seq / "calib.txt").write_text("Tr: " + " ".join(map(str, tr[:3].ravel())) + "\n")
    lidar_pose = np.eye(4)
    lidar_pose[:3, 3] = [2.0, 0.0, 0.0]  # 2 m forward along the LiDAR's x
    write_poses(seq / "poses.txt", (tr @ lidar_pose @ np.linalg.inv(tr))[None])
    dataset = open_dataset(tmp_path, reader="semantickitti")
    frame = dataset.sequence("08").frame(0)
    np.testing.assert_allclose(frame.pose, lidar_pose, atol=1e-7)
    assert dataset.ontology.name_of(int(frame.labels[0])) == "road"


def test_summary_histogram_adds_up_to_every_row(tmp_path: Path):
    write_rellis_sequence(tmp_path, n_frames=2, n_points=100)
    summary = summarise_sequence(open_dataset(tmp_path), "00000")
    assert summary.has_poses and summary.route_length == pytest.approx(0.5)
    assert summary.frames[0].histogram == {"void": 25, "tree": 25, "grass": 50}
    assert summary.total_histogram()["grass"] == 100


class TestRealRellisFrames:
    """The two real RELLIS-3D frames in ../shared/data (skipped where that folder is absent)."""

    def test_frame_shape_and_padding(self, real_data: Path):
        seq = open_dataset(real_data).sequence("00000")
        assert seq.indices == [1, 104] and seq.poses is None
        for frame in seq.frames():
            assert frame.n_raw == 131072  # 64 × 2048 rows
            assert 0.35 < frame.n_padding / frame.n_raw < 0.45  # about 40 % no-return rows
            assert frame.n_nonfinite == 0
            assert np.abs(frame.points[:, :3]).sum(axis=1).min() > 0

    def test_class_histograms(self, real_data: Path):
        summary = summarise_sequence(open_dataset(real_data), "00000")
        first, second = summary.frames
        assert first.histogram["grass"] == 18569
        assert first.histogram == {
            "void": 69291,
            "grass": 18569,
            "tree": 18351,
            "person": 520,
            "fence": 522,
            "bush": 2532,
            "concrete": 19919,
            "puddle": 1286,
            "mud": 82,
        }
        assert sum(second.histogram.values()) == 131072
        assert second.histogram["concrete"] == 20242 and second.histogram["bush"] == 3360
        # every padding row is labelled void
        assert first.histogram["void"] >= first.n_padding

"""The simulated dataset on disk: RELLIS-3D layout, read back, same seed same bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from terracld.data import open_dataset
from terracld.data.poses import read_poses
from terracld.errors import TerraError
from terracld.sim.config import SimConfig, quick_config
from terracld.sim.simulate import simulate_dataset

FRAMES = 3
COLUMNS = 256
BEAMS = 64


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate_dataset(
        quick_config(seed=7, frames=FRAMES), tmp_path_factory.mktemp("a"), progress=False
    )


def _data_files(root: Path) -> dict[str, bytes]:
    """Every output file but the PNG previews, by relative path."""
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.suffix != ".png"
    }


def test_layout_is_rellis3d(dataset: Path) -> None:
    for seq in ("00000", "00001", "00002"):  # training, validation, test
        bins = sorted((dataset / seq / "os1_cloud_node_kitti_bin").iterdir())
        labels = sorted((dataset / seq / "os1_cloud_node_semantickitti_label_id").iterdir())
        assert [p.name for p in bins] == [f"{i:06d}.bin" for i in range(FRAMES)]
        assert [p.name for p in labels] == [f"{i:06d}.label" for i in range(FRAMES)]
        assert all(p.stat().st_size == BEAMS * COLUMNS * 16 for p in bins)
        assert all(p.stat().st_size == BEAMS * COLUMNS * 4 for p in labels)
        assert len((dataset / seq / "poses.txt").read_text().splitlines()) == FRAMES
        assert (dataset / seq / "calib.txt").read_text().startswith("P0:")
    for name in (
        "world.png",
        "scan.png",
        "sim_config.yaml",
        "world_config.yaml",
        "truth/world/height.npy",
        "truth/world/classes.npy",
        "truth/00000/route.npy",
        "truth/00001/poses_true.txt",
    ):
        assert (dataset / name).is_file(), name
    config = SimConfig.model_validate(yaml.safe_load((dataset / "sim_config.yaml").read_text()))
    assert config == quick_config(seed=7, frames=FRAMES)
    scoring = yaml.safe_load((dataset / "world_config.yaml").read_text())
    assert scoring["ground_truth"]["traversable"] == ["grass", "puddle", "asphalt", "concrete"]


def test_padding_rows_are_zero_and_void(dataset: Path) -> None:
    seq = dataset / "00000"
    points = np.fromfile(seq / "os1_cloud_node_kitti_bin" / "000000.bin", np.float32)
    points = points.reshape(-1, 4)  # (R, 4)
    labels = np.fromfile(seq / "os1_cloud_node_semantickitti_label_id" / "000000.label", np.uint32)
    pad = np.all(points[:, :3] == 0, axis=1)
    assert 0.2 < pad.mean() < 0.8  # sky above, returns below, as in the real frames
    assert (points[pad] == 0).all() and (labels[pad] == 0).all()
    assert (labels[~pad] & 0xFFFF).min() > 0  # every return carries a class


def test_reader_reads_the_output_back(dataset: Path) -> None:
    ds = open_dataset(dataset, reader="rellis3d")
    assert ds.sequences() == ["00000", "00001", "00002"]
    seq = ds.sequence("00000")
    assert list(seq.indices) == list(range(FRAMES))
    poses = read_poses(dataset / "00000" / "poses.txt")
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-9)
    for i in seq.indices:
        frame = seq.frame(i)
        raw = np.fromfile(
            dataset / "00000" / "os1_cloud_node_kitti_bin" / f"{i:06d}.bin", np.float32
        ).reshape(-1, 4)
        keep = np.any(raw[:, :3] != 0, axis=1)
        assert frame.n_raw == BEAMS * COLUMNS
        assert frame.n_padding == int((~keep).sum())
        np.testing.assert_array_equal(frame.points, raw[keep])
        assert frame.labels is not None and len(frame.labels) == len(frame.points)
        np.testing.assert_allclose(frame.pose, poses[i], atol=1e-8)


def test_same_seed_same_bytes_other_seed_other_bytes(dataset: Path, tmp_path: Path) -> None:
    again = simulate_dataset(quick_config(seed=7, frames=FRAMES), tmp_path / "b", progress=False)
    assert _data_files(again) == _data_files(dataset)
    other = simulate_dataset(quick_config(seed=8, frames=1), tmp_path / "c", progress=False)
    assert (
        _data_files(other)["00000/os1_cloud_node_kitti_bin/000000.bin"]
        != _data_files(dataset)["00000/os1_cloud_node_kitti_bin/000000.bin"]
    )


def test_pose_noise_changes_poses_txt_and_keeps_the_truth(dataset: Path, tmp_path: Path) -> None:
    config = quick_config(seed=7, frames=FRAMES)
    config.pose_noise.enabled = True
    noisy = simulate_dataset(config, tmp_path / "n", progress=False)
    reported = read_poses(noisy / "00000" / "poses.txt")
    true = read_poses(noisy / "truth" / "00000" / "poses_true.txt")
    np.testing.assert_allclose(true, read_poses(dataset / "00000" / "poses.txt"), atol=1e-8)
    assert np.abs(reported[1:, :3, 3] - true[1:, :3, 3]).max() > 1e-4
    # The scans are those of the true poses, noise or not.
    name = "00000/os1_cloud_node_kitti_bin/000001.bin"
    assert (noisy / name).read_bytes() == (dataset / name).read_bytes()


def test_bad_output_folder_is_an_input_error(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(TerraError, match="is a file"):
        simulate_dataset(quick_config(frames=1), target, progress=False)


def test_cli_simulate_writes_a_dataset_and_rejects_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    from terracld.cli.main import main
    from terracld.config import config_to_yaml

    config_file = tmp_path / "quick.yaml"
    config_file.write_text(config_to_yaml(quick_config()))
    out = tmp_path / "out"
    argv = [
        "terracld",
        "simulate",
        "--config",
        str(config_file),
        "--world",
        "gobi",
        "--seed",
        "3",
        "--frames",
        "2",
        "--sequences",
        "1",
        "--out",
        str(out),
        "--quiet",
    ]
    monkeypatch.setattr("sys.argv", argv)
    with pytest.raises(SystemExit) as done:
        main()
    assert done.value.code == 0
    written = yaml.safe_load((out / "sim_config.yaml").read_text())
    assert written["world"]["style"] == "gobi" and written["seed"] == 3
    assert written["lidar"]["columns"] == COLUMNS  # from the file, not overridden
    assert sorted(p.name for p in (out / "00000" / "os1_cloud_node_kitti_bin").iterdir()) == [
        "000000.bin",
        "000001.bin",
    ]
    assert not (out / "00001").exists()
    for bad in (["--frames", "0"], ["--world", "desert"]):
        monkeypatch.setattr("sys.argv", [*argv[:-3], *bad, "--out", str(tmp_path / "x")])
        with pytest.raises(SystemExit) as failed:
            main()
        assert failed.value.code == 2
        assert "terracld: error:" in capsys.readouterr().err


@pytest.mark.parametrize("style", ["meadow", "gobi", "hills"])
def test_every_world_has_a_valid_ground_truth_table(style: str) -> None:
    from terracld.config import load_config
    from terracld.sim.styles import STYLES
    from terracld.sim.worlds import world_config

    assert style in STYLES
    config = load_config(base=world_config(style))
    gt = config.ground_truth
    assert "grass" in gt.traversable and "bush" in gt.risky
    assert ("dirt" in gt.traversable) == (style != "meadow")  # bare earth is driven on there
    assert "rubble" not in gt.traversable and "tree" not in gt.traversable


def test_simulated_worlds_are_not_levelled() -> None:
    """The simulator's poses are in a level frame; auto-levelling took the hills' relief for a
    tilted frame (mean up vector 12–16° off on the routes of seed 0)."""
    from terracld.config import load_config
    from terracld.sim.worlds import world_config_path

    for style in ("meadow", "gobi", "hills"):
        assert load_config(world_config_path(style)).data.level_world == "never"


@pytest.mark.parametrize("style", ["meadow", "gobi", "hills"])
def test_the_scoring_config_carries_the_simulated_vehicle(style: str, tmp_path: Path) -> None:
    """``world_config.yaml`` names the vehicle that drove: an experiment run with it as its
    ``--config`` finds that vehicle's wheel tracks and limits, not the defaults'."""
    from terracld.config import VehicleConfig, load_config
    from terracld.sim.simulate import scoring_config_text
    from terracld.sim.worlds import world_config_path

    vehicle = VehicleConfig(
        length=3.0, width=2.0, wheelbase=2.2, track=1.7, lidar_xyz=(0.0, 0.0, 2.0), max_step=0.3
    )
    config = quick_config(seed=1, style=style).model_copy(update={"vehicle": vehicle})
    path = tmp_path / "world_config.yaml"
    path.write_text(scoring_config_text(config))
    loaded = load_config(path)
    assert loaded.vehicle == vehicle and loaded.vehicle != VehicleConfig()
    assert loaded.ground_truth == load_config(world_config_path(style)).ground_truth
    assert loaded.data.level_world == "never"


def test_the_written_scoring_config_names_the_default_vehicle(dataset: Path) -> None:
    from terracld.config import load_config

    written = load_config(dataset / "world_config.yaml")
    assert written.vehicle == quick_config(seed=7, frames=FRAMES).vehicle

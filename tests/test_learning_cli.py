"""``terracld train`` then ``terracld predict`` end to end on a tiny synthetic sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from conftest import tiny_settings
from terracld.cli.main import app
from terracld.config import TerraConfig
from terracld.data.poses import write_poses

TINY = [
    *tiny_settings(key_frames=3),
    "labels.past_frames=3",
    "labels.future_frames=3",
]

pytestmark = pytest.mark.usefixtures("tiny_schedule")


def write_sequence(root: Path, frames: int = 6) -> Path:
    """Flat ground with a 0.5 m box, seen from a LiDAR 1.4 m up driving along x."""
    rng = np.random.default_rng(0)
    seq = root / "00000"
    (seq / "os1_cloud_node_kitti_bin").mkdir(parents=True)
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, 0, 3] = np.arange(frames) * 0.3
    poses[:, 2, 3] = 1.4
    for t in range(frames):
        xy = rng.uniform(-3.0, 3.0, size=(4000, 2))
        z = np.where((np.abs(xy[:, 0] - 1.5) < 0.4) & (np.abs(xy[:, 1] + 1.0) < 0.4), 0.5, 0.0)
        z = z + rng.normal(0.0, 0.01, size=len(z))
        world = np.column_stack([xy[:, 0] + poses[t, 0, 3], xy[:, 1], z])
        local = world - poses[t, :3, 3]
        pts = np.column_stack([local, np.ones(len(local))]).astype(np.float32)
        pts.tofile(seq / "os1_cloud_node_kitti_bin" / f"{t:06d}.bin")
    write_poses(seq / "poses.txt", poses)
    return seq


def test_train_then_predict(tmp_path: Path) -> None:
    write_sequence(tmp_path / "data")
    sets = [a for s in TINY for a in ("--set", s)]
    run = tmp_path / "run"
    runner = CliRunner()
    res = runner.invoke(
        app,
        [
            "train",
            str(tmp_path / "data"),
            "--seq",
            "00000",
            "--out",
            str(run),
            "--epochs",
            "2",
            "-q",
            *sets,
        ],
    )
    assert res.exit_code == 0, res.output + repr(res.exception)
    for name in ("config.yaml", "log.csv", "checkpoint.pt", "model.pt"):
        assert (run / name).exists(), name
    assert len((run / "log.csv").read_text().strip().splitlines()) == 3
    blob = torch.load(run / "model.pt", weights_only=False)
    assert len(blob["levels"]) == TerraConfig().learning.k and blob["levels"][0] == 0
    limit = blob["drive_limit"]  # the driven cells' cost scales, for cells beyond the drive
    assert limit["quantile"] == 0.99 and limit["threshold"] > 0 and len(limit["scales"]) == 3
    stats = blob["class_statistics"]  # what the wheels drove, for the K -> level rule
    # the prototypes refitted to the trained encoder, the map predicted by them
    assert blob["class_from"] == "prototypes"
    trained = torch.load(run / "checkpoint.pt", weights_only=False)["learner"]["prototypes"]
    assert not torch.equal(blob["state_dict"]["prototypes"], trained)
    assert stats["driven_height"] > 0 and np.isfinite(stats["driven_slope"])

    pred = tmp_path / "pred"
    res = runner.invoke(
        app,
        [
            "predict",
            str(tmp_path / "data"),
            "--seq",
            "00000",
            "--frames",
            "2,5",
            "--model",
            str(run / "model.pt"),
            "--out",
            str(pred),
            "--maps",
            str(run / "maps"),
            "-q",
            *sets,
        ],
    )
    assert res.exit_code == 0, res.output + repr(res.exception)
    with np.load(pred / "P_000002.npz") as z:
        assert z["class"].shape == (24, 24) and z["class"].dtype == np.uint8
        assert z["level"].dtype == np.uint8 and set(np.unique(z["level"])) <= {0, 1, 2, 255}
        assert z["confidence"].dtype == np.float32
        assert float(z["cell_size"]) == 0.2
    assert (pred / "png" / "level_000005.png").exists()


def test_predict_blocks_cells_beyond_the_drive(tmp_path: Path) -> None:
    """A class table that calls everything traversable still leaves the box non-traversable;
    with no per-cell stage (``levels.stages=[]``) the table alone is the map."""
    write_sequence(tmp_path / "data")
    sets = [a for s in TINY for a in ("--set", s)]
    runner = CliRunner()
    run = tmp_path / "run"
    train = ["train", str(tmp_path / "data"), "--seq", "00000", "--out", str(run)]
    res = runner.invoke(app, [*train, "--epochs", "1", "-q", *sets])
    assert res.exit_code == 0, res.output + repr(res.exception)
    table = "levels.mapping=[" + ",".join(["traversable"] * TerraConfig().learning.k) + "]"
    levels = {}
    for name, stages in (("on", "[beyond_drive]"), ("off", "[]")):
        predict = ["predict", str(tmp_path / "data"), "--seq", "00000", "--frames", "3"]
        where = ["--model", str(run / "model.pt"), "--out", str(tmp_path / name), "--no-png"]
        limit = ["--set", table, "--set", f"levels.stages={stages}"]
        res = runner.invoke(app, [*predict, *where, "-q", *sets, *limit])
        assert res.exit_code == 0, res.output + repr(res.exception)
        with np.load(tmp_path / name / "P_000003.npz") as z:
            levels[name] = z["level"]
    assert set(np.unique(levels["off"])) <= {0, 255}
    changed = levels["on"] != levels["off"]
    assert changed.any() and (levels["on"][changed] == 2).all()
    assert changed.sum() < 0.2 * (levels["off"] == 0).sum()  # the box's cells, not the ground

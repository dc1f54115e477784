"""Shared fixtures: datasets the tests write themselves, and the bundled real frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from terracld.data.poses import write_poses

REAL_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "rellis3d-examples"


@pytest.fixture
def real_data() -> Path:
    if not (REAL_DATA / "00000" / "os1_cloud_node_kitti_bin").is_dir():
        pytest.skip(f"the real RELLIS-3D example frames are not at {REAL_DATA}")
    return REAL_DATA


def tiny_settings(**learning: object) -> list[str]:
    """``--set`` overrides of a model and a training small enough for a test (a 24-cell map,
    3×3 patches, windows of 4×4 patches, D = 8, one block); ``learning`` adds or replaces
    ``learning.*`` values (``queue=64`` gives ``learning.queue=64``). With the ``tiny_schedule``
    fixture the prototypes are seeded from epoch 1."""
    base = {
        "queue": 128,
        "workers": 0,
        "batch_size": 4,
        "windows_per_frame": 2,
        "warmup_epochs": 1,
    }
    base.update(learning)
    return [
        "grid.size=4.8",
        "patch.m=3",
        "patch.w=4",
        "model.dim=8",
        "model.depth=1",
        "model.heads=2",
        *(f"learning.{key}={value}" for key, value in base.items()),
    ]


@pytest.fixture
def tiny_schedule(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tiny run's schedule, in this process: ψ seeded at the first step of epoch 1."""
    from terracld.learning import step

    monkeypatch.setattr(step, "PROTOTYPE_SEED_EPOCH", 1)


def straight_poses(n: int, step: float = 0.5) -> np.ndarray:
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = np.arange(n) * step
    return poses


def write_rellis_sequence(
    root: Path,
    name: str = "00000",
    n_frames: int = 3,
    n_points: int = 100,
    labels: bool = True,
    poses: np.ndarray | bool | None = True,
    seed: int = 0,
) -> Path:
    """A small RELLIS-3D sequence: random points with every fourth row zero padding."""
    rng = np.random.default_rng(seed)
    seq = root / name
    (seq / "os1_cloud_node_kitti_bin").mkdir(parents=True)
    if labels:
        (seq / "os1_cloud_node_semantickitti_label_id").mkdir()
    for i in range(n_frames):
        pts = rng.normal(size=(n_points, 4)).astype(np.float32)
        pts[:, 3] = np.abs(pts[:, 3])  # a return's intensity is not negative
        pts[::4] = 0.0  # no-return rows
        pts.tofile(seq / "os1_cloud_node_kitti_bin" / f"{i:06d}.bin")
        if labels:
            lab = np.where(np.arange(n_points) % 4 == 0, 0, 3).astype(np.uint32)
            lab[1::4] = 4 | (7 << 16)  # tree, with an instance id in the high bits
            lab.tofile(seq / "os1_cloud_node_semantickitti_label_id" / f"{i:06d}.label")
    if poses is True:
        write_poses(seq / "poses.txt", straight_poses(n_frames))
    elif isinstance(poses, np.ndarray):
        write_poses(seq / "poses.txt", poses)
    return seq


@pytest.fixture(scope="session")
def tiny_world_3(tmp_path_factory) -> Path:
    """Training, validation and test routes (16 scans each at 2 Hz, 1 m a scan) of a small
    meadow: the protocol's three routes in a few seconds."""
    from terracld.sim.config import quick_config
    from terracld.sim.simulate import simulate_dataset

    config = quick_config(seed=1, frames=16, sequences=3)  # seed 0: 17 observed track cells
    config.lidar.rate = 2.0
    return simulate_dataset(config, tmp_path_factory.mktemp("world3"), progress=False)

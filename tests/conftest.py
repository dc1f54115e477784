"""Shared fixtures: datasets the tests write themselves, and the bundled real frames. The
``lint`` marker on the tests that read comments, docs and imports rather than run the code, and
a terminal summary that counts those apart from the behaviour tests."""

from __future__ import annotations

import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from terracld.data.poses import write_poses

REAL_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "rellis3d-examples"

# The test files that check the source text and the documentation (comments and docstrings,
# links and citations, the import graph), not what the code does; each of their tests is
# marked ``lint``.
LINT_FILES = frozenset({"test_docs.py", "test_narrative.py", "test_imports.py"})
# A test's outcome, from the reports of its phases: the latest category in this order wins (a
# failed call with an error in teardown is a failure; an error only in setup or teardown is an
# error).
_PRECEDENCE = ("passed", "xfailed", "xpassed", "skipped", "error", "failed")
_SHOWN = ("passed", "failed", "error", "skipped", "xfailed", "xpassed")


@pytest.hookimpl(tryfirst=True)  # before ``-m`` deselects, so that ``-m lint`` selects them
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in LINT_FILES:
            item.add_marker(pytest.mark.lint)


def _counts(outcomes: Counter[str]) -> str:
    always = {"passed", "failed"}
    return ", ".join(
        f"{outcomes[name]} {'errors' if name == 'error' and outcomes[name] > 1 else name}"
        for name in _SHOWN
        if name in always or outcomes[name]
    )


def pytest_terminal_summary(terminalreporter) -> None:
    """One line for the behaviour tests and one for the lint tests, each with its outcomes, so
    that the count of tests that run the code is read apart from the lint checks."""
    outcome: dict[str, str] = {}
    lint: set[str] = set()
    for name in _PRECEDENCE:
        for report in terminalreporter.stats.get(name, []):
            nodeid = getattr(report, "nodeid", None)
            if not nodeid:
                continue
            outcome[nodeid] = name
            if "lint" in getattr(report, "keywords", {}):
                lint.add(nodeid)
    if not outcome:
        return
    behaviour = Counter(o for n, o in outcome.items() if n not in lint)
    checks = Counter(o for n, o in outcome.items() if n in lint)
    terminalreporter.write_sep("-", "behaviour and lint tests")
    for kind, outcomes in (("behaviour", behaviour), ("lint", checks)):
        n = outcomes.total()
        what = " (comments, docs, imports)" if kind == "lint" else ""
        tests = "test" if n == 1 else "tests"
        terminalreporter.write_line(f"{n} {kind} {tests}{what}: {_counts(outcomes)}")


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


def run_terracld(*args: object) -> subprocess.CompletedProcess:
    """``terracld ARGS`` run in this process as the console script runs it (a fresh interpreter
    would import torch and compile the numba kernels again): its status and what it printed."""
    import contextlib
    import io
    import logging
    import sys

    from terracld.cli.main import main

    argv, out, err = sys.argv, io.StringIO(), io.StringIO()
    sys.argv = ["terracld", *map(str, args)]
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as exc:  # anything else escaping main() is a traceback: the test fails
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
        logging.getLogger().handlers.clear()
    return subprocess.CompletedProcess(sys.argv, code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory) -> Path:
    """Two 16-scan routes of a small meadow, scanned at 2 Hz so that the vehicle moves 1 m/scan."""
    from terracld.sim.config import quick_config
    from terracld.sim.simulate import simulate_dataset

    config = quick_config(seed=0, frames=16, sequences=2)
    config.lidar.rate = 2.0
    return simulate_dataset(config, tmp_path_factory.mktemp("world"), progress=False)


STREAM_TINY = [
    "grid.size=20.0",  # 100 x 100 cells
    "patch.w=5",
    "model.dim=8",
    "model.depth=1",
    "model.heads=2",
    "learning.queue=256",
    "learning.workers=0",
    "learning.batch_size=4",
    "learning.windows_per_frame=2",
    "learning.key_frames=3",
    "learning.warmup_epochs=0",
    "labels.past_frames=4",
    "labels.future_frames=4",
]


@pytest.fixture(scope="session")
def stream_model(tiny_world: Path, tmp_path_factory) -> Path:
    """``model.pt`` of one epoch on ``tiny_world``'s route 00000 with ``STREAM_TINY``, no
    student (read only: copy to change)."""
    from typer.testing import CliRunner

    from terracld.cli.main import app

    run = tmp_path_factory.mktemp("stream_model")
    args = ["train", str(tiny_world), "--seq", "00000", "--out", str(run), "--epochs", "1"]
    sets = [a for s in STREAM_TINY for a in ("--set", s)]
    res = CliRunner().invoke(app, [*args, "--no-student", "-q", *sets])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return run / "model.pt"


@pytest.fixture(scope="session")
def tiny_world_3(tmp_path_factory) -> Path:
    """Training, validation and test routes (16 scans each at 2 Hz, 1 m a scan) of a small
    meadow: the protocol's three routes in a few seconds."""
    from terracld.sim.config import quick_config
    from terracld.sim.simulate import simulate_dataset

    config = quick_config(seed=1, frames=16, sequences=3)  # seed 0: 17 observed track cells
    config.lidar.rate = 2.0
    return simulate_dataset(config, tmp_path_factory.mktemp("world3"), progress=False)


@pytest.fixture(scope="session")
def quick_model_3(tiny_world_3: Path, tmp_path_factory) -> Path:
    """``model.pt`` of ``terracld train`` on ``tiny_world_3``'s training route with its world's
    settings and ``benchmark --quick``'s model, without a student (read only: copy to change)."""
    import subprocess
    import sys

    from terracld.experiment.benchmark import QUICK

    run = tmp_path_factory.mktemp("quick_model_3")
    sets = [a for s in [*QUICK.overrides, "distill.with_training=false"] for a in ("--set", s)]
    args = ["train", tiny_world_3, "--seq", "00000", "--out", run, "-q"]
    config = ["--config", tiny_world_3 / "world_config.yaml"]
    cmd = [sys.executable, "-m", "terracld", *map(str, [*args, *config, *sets])]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return run / "model.pt"


KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "kitti-odometry-00"
KITTI_PRESET = Path(__file__).resolve().parents[1] / "configs" / "kitti.yaml"


@pytest.fixture(scope="session")
def kitti() -> Path:
    """The ten real KITTI scans of ../shared/data (skipped, naming the path, where absent)."""
    if not (KITTI / "sequences" / "00" / "velodyne").is_dir():
        pytest.skip(f"the real KITTI scans are not at {KITTI}")
    return KITTI


@pytest.fixture(scope="session")
def kitti_preset():
    """The KITTI car's configuration (configs/kitti.yaml)."""
    from terracld.config import load_config

    return load_config(KITTI_PRESET)


@pytest.fixture(scope="session")
def kitti_sequence(kitti: Path, kitti_preset):
    """Sequence 00 of the KITTI scans, read with the KITTI preset."""
    from terracld.data.factory import open_from_config

    t_body_lidar = kitti_preset.vehicle.body_to_lidar()
    return open_from_config(kitti, kitti_preset.data, None, t_body_lidar).sequence("00")

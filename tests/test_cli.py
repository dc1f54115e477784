"""The command line: output, exit status, and one-line errors with no traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import write_rellis_sequence


def terracld(*args: str | Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "terracld", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def assert_one_line_error(result: subprocess.CompletedProcess, needle: str) -> None:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and needle in lines[0], result.stderr


def test_info_on_real_frames(real_data: Path):
    result = terracld("info", real_data, "--quiet")
    assert result.returncode == 0, result.stderr
    assert "000001" in result.stdout and "000104" in result.stdout
    grass = next(line for line in result.stdout.splitlines() if "grass" in line)
    assert "18569" in grass and "18040" in grass
    assert "no poses.txt" in result.stdout


def test_info_reports_route_length(tmp_path: Path):
    write_rellis_sequence(tmp_path, n_frames=5)
    result = terracld("info", tmp_path, "--seq", "00000", "--frames", "0-3", "-q")
    assert result.returncode == 0, result.stderr
    assert "route 2.0 m" in result.stdout and "frames read" in result.stdout


@pytest.mark.parametrize(
    ("break_it", "needle"),
    [
        (
            lambda s: (s / "os1_cloud_node_kitti_bin" / "000001.bin").write_bytes(b"x" * 17),
            "000001.bin: size 17 bytes is not a multiple of 16",
        ),
        (
            lambda s: (s / "os1_cloud_node_semantickitti_label_id" / "000000.label").write_bytes(
                b"\0" * 8
            ),
            "000000.label: holds 2 labels but its scan has 100 points",
        ),
        (lambda s: (s / "poses.txt").write_text("1 0 0 0\n"), "poses.txt: line 1 has 4 values"),
    ],
)
def test_bad_input_is_one_line_and_status_2(tmp_path: Path, break_it, needle):
    seq = write_rellis_sequence(tmp_path)
    break_it(seq)
    assert_one_line_error(terracld("info", tmp_path, "-q"), needle)


def test_bad_config_is_one_line_and_status_2(tmp_path: Path):
    write_rellis_sequence(tmp_path)
    result = terracld("info", tmp_path, "--set", "grid.cell_size=-0.2")
    assert_one_line_error(result, "grid.cell_size: must be positive")


def test_missing_dataset(tmp_path: Path):
    assert_one_line_error(terracld("info", tmp_path / "none"), "dataset folder not found")


def test_help_lists_commands():
    result = terracld("--help")
    assert result.returncode == 0 and "info" in result.stdout


@pytest.mark.timeout(1500)  # three full-size routes: minutes on a loaded 2-core machine
def test_demo_runs_end_to_end_on_a_small_world(tmp_path: Path, monkeypatch):
    """The demo needs no real frames: without them its third step says it is skipped."""
    from conftest import REAL_DATA
    from test_experiment import TINY

    monkeypatch.setenv("TERRACLD_REAL_DATA", str(tmp_path / "no-real-frames"))
    sets = [arg for s in TINY for arg in ("--set", s)]
    args = [
        "demo",
        "--out",
        tmp_path / "demo",
        "--frames",
        "40",
        "--columns",
        "256",
        "--test-frames",
        "0:40:20",
        "--methods",
        "rule,cld",
    ]
    result = terracld(*args, *sets, "-q", timeout=900)  # three full-size routes
    assert result.returncode == 0, result.stderr
    experiment = tmp_path / "demo" / "experiment"
    assert (experiment / "report.md").is_file() and (experiment / "config.yaml").is_file()
    for name in ("rule", "cld"):
        metrics = json.loads((experiment / name / "metrics.json").read_text())
        assert metrics["sequences"] == {"training": "00000", "validation": "00001", "test": "00002"}
        assert metrics["validation"]["frames"] == 3  # every 15th of 40
        assert "oracle" in metrics
    assert "3. skipped: no real RELLIS-3D frames at" in result.stdout
    assert not list((tmp_path / "demo").rglob("INCOMPLETE"))
    real = ["--real-data", REAL_DATA] if REAL_DATA.is_dir() else []
    again = terracld(*args, *real, *sets, "-q", timeout=600)  # the simulation is reused
    assert again.returncode == 0 and "reusing the simulated meadow world" in again.stdout
    if real:
        assert "grass" in again.stdout  # the real frames' summary


def test_demo_with_a_missing_real_data_folder(tmp_path: Path):
    result = terracld("demo", "--out", tmp_path / "demo", "--real-data", tmp_path / "none")
    assert_one_line_error(result, f"{tmp_path / 'none'}: --real-data: folder not found")
    assert not (tmp_path / "demo").exists()

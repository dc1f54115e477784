"""The command line: output, exit status, and one-line errors with no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from conftest import write_rellis_sequence


def terracld(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "terracld", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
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


def test_demo_runs_end_to_end_on_a_small_world(tmp_path: Path, real_data: Path):
    from test_experiment import TINY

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
        "--real-data",
        real_data,
    ]
    result = terracld(*args, *sets, "-q")
    assert result.returncode == 0, result.stderr
    experiment = tmp_path / "demo" / "experiment"
    assert (experiment / "report.md").is_file() and (experiment / "config.yaml").is_file()
    for name in ("rule", "cld"):
        assert (experiment / name / "metrics.json").is_file()
    assert "grass" in result.stdout  # the real frames' summary
    again = terracld(*args, *sets, "-q")  # the simulation is reused, not redone
    assert again.returncode == 0 and "reusing the simulated meadow world" in again.stdout

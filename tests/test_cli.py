"""The command line: output, exit status, and one-line errors with no traceback."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_terracld, write_rellis_sequence


def terracld_process(*args: str | Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m terracld ARGS`` in an interpreter of its own."""
    return subprocess.run(
        [sys.executable, "-m", "terracld", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def terracld(*args: str | Path) -> subprocess.CompletedProcess:
    return run_terracld(*args)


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
    result = terracld_process("--help")
    assert result.returncode == 0 and "info" in result.stdout


@pytest.mark.timeout(1500)  # three full-size routes: minutes on a loaded 2-core machine
def test_demo_runs_end_to_end_on_a_small_world(tmp_path: Path, monkeypatch):
    """The demo needs no real frames: without them its third and fourth steps say they are
    skipped (``tests/test_real_check.py`` runs the fourth)."""
    from conftest import REAL_DATA
    from test_experiment import TINY

    monkeypatch.setenv("TERRACLD_REAL_DATA", str(tmp_path / "no-real-frames"))
    monkeypatch.setenv("TERRACLD_REAL_KITTI", str(tmp_path / "no-real-scans"))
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
    result = terracld(*args, *sets, "-q")  # three full-size routes
    assert result.returncode == 0, result.stderr
    experiment = tmp_path / "demo" / "experiment"
    assert (experiment / "report.md").is_file() and (experiment / "config.yaml").is_file()
    for name in ("rule", "cld"):
        metrics = json.loads((experiment / name / "metrics.json").read_text())
        assert metrics["sequences"] == {"training": "00000", "validation": "00001", "test": "00002"}
        assert metrics["validation"]["frames"] == 3  # every 15th of 40
        assert "oracle" in metrics
    assert "3. skipped: no real RELLIS-3D frames at" in result.stdout
    assert "4. skipped: no labelled SemanticKITTI scans at" in result.stdout
    assert not list((tmp_path / "demo").rglob("INCOMPLETE"))
    real = ["--real-data", REAL_DATA] if REAL_DATA.is_dir() else []
    rule = [*args[: args.index("--methods")], "--methods", "rule"]
    again = terracld(*rule, *real, *sets, "-q")  # the simulation is reused
    assert again.returncode == 0 and "reusing the simulated meadow world" in again.stdout
    if real:
        assert "grass" in again.stdout  # the real frames' summary


README = Path(__file__).resolve().parents[1] / "README.md"
DEMO_TOLERANCE = 0.01  # of each score the README gives for the full demo
_N = r"(\d\.\d+)"
# The README's sentence on the full demo's scores (whitespace as one space): the test route
# scored every STEP-th frame, ours / rule-based / ORDAE-style; then each one's validation mIoU;
# the student's agreement; the sim-to-real check on the SemanticKITTI scans.
_DEMO_SCORES = re.compile(
    rf"test route, every (\d+)(?:st|nd|rd|th) frame: ours PA {_N} / mIoU {_N}, "
    rf"rule-based {_N} / {_N}, ORDAE-style {_N} / {_N}; validation mIoU {_N}, {_N}, {_N}"
)
_DEMO_STUDENT = re.compile(rf"the student agrees with the teacher on {_N} of the validation route")
_DEMO_REAL = re.compile(
    rf"the sim-to-real check on the three SemanticKITTI scans PA {_N} / mIoU {_N}"
)


def readme_demo_figures(text: str) -> dict:
    """The full demo's figures as the README states them: ``test_step``, per method (``cld``,
    ``rule``, ``ordae``) ``pa``, ``miou`` and ``val_miou``, ``student_level_agreement`` and
    ``real`` (``pa``, ``miou``); an AssertionError naming the figure the README lacks."""
    flat = " ".join(text.split())
    scores, student, real = (p.search(flat) for p in (_DEMO_SCORES, _DEMO_STUDENT, _DEMO_REAL))
    assert scores, "README: no demo sentence 'test route, every Nth frame: ours PA … / mIoU …'"
    assert student, "README: no demo figure 'the student agrees with the teacher on …'"
    assert real, "README: no demo figure 'the sim-to-real check … PA … / mIoU …'"
    step, *values = scores.groups()
    test, val = [float(v) for v in values[:6]], [float(v) for v in values[6:]]
    return {
        "test_step": int(step),
        **{
            name: {"pa": test[2 * i], "miou": test[2 * i + 1], "val_miou": val[i]}
            for i, name in enumerate(("cld", "rule", "ordae"))
        },
        "student_level_agreement": float(student.group(1)),
        "real": {"pa": float(real.group(1)), "miou": float(real.group(2))},
    }


def demo_figures_off(experiment: Path, figures: dict, with_real: bool) -> dict:
    """Each figure of a demo's ``experiment`` folder further than DEMO_TOLERANCE from the
    README's ``figures``: name -> (the run's, the README's); the sim-to-real check's with
    ``with_real``."""
    summary = json.loads((experiment / "results.json").read_text())
    assert summary["test_frames"][:2] == [0, figures["test_step"]]
    got: dict[str, float] = {}
    want: dict[str, float] = {}
    for name in ("cld", "rule", "ordae"):
        m, f = summary["metrics"][name], figures[name]
        got |= {f"{name} PA": m["pa"], f"{name} mIoU": m["miou"]}
        got[f"{name} validation mIoU"] = m["validation"]["miou"]
        want |= {f"{name} PA": f["pa"], f"{name} mIoU": f["miou"]}
        want[f"{name} validation mIoU"] = f["val_miou"]
    student = summary["metrics"]["cld"]["student"]
    assert student["written"], student
    got["student level agreement"] = student["val_level_agreement"]
    want["student level agreement"] = figures["student_level_agreement"]
    if with_real:
        report = (experiment / "report.md").read_text()
        row = re.search(rf"^\| \*\*all 3\*\* \| {_N} \| {_N} \|", report, re.MULTILINE)
        assert row, "report.md: no row of all three real scans"
        got |= {"real PA": float(row.group(1)), "real mIoU": float(row.group(2))}
        want |= {"real PA": figures["real"]["pa"], "real mIoU": figures["real"]["miou"]}
    return {k: (got[k], want[k]) for k in want if abs(got[k] - want[k]) > DEMO_TOLERANCE}


def test_the_readme_states_the_full_demos_figures():
    """The README's demo figures parse (the slow demo test compares a run with them), are
    scores, and state our method above the rule-based baseline on both routes."""
    figures = readme_demo_figures(README.read_text())
    assert figures["test_step"] == 3  # the demo's default --test-frames 0:100000:3
    for name in ("cld", "rule", "ordae"):
        assert all(0 < figures[name][k] < 1 for k in ("pa", "miou", "val_miou")), name
    for key in ("miou", "val_miou"):
        assert figures["cld"][key] > figures["rule"][key], key
    assert 0 < figures["student_level_agreement"] <= 1
    assert all(0 < v < 1 for v in figures["real"].values())
    with pytest.raises(AssertionError, match="no demo sentence"):
        readme_demo_figures("test route, every 3rd frame: ours PA 0.88")


@pytest.mark.slow
@pytest.mark.timeout(3600)  # about 12 minutes on a 2-core CPU, twice that on a loaded one
def test_the_full_demo_gives_the_readmes_figures(tmp_path: Path):
    """``terracld demo --out DIR -q`` with its defaults scores within DEMO_TOLERANCE of every
    figure the README states for it: PA and mIoU of each method on the test route, their
    validation mIoU, the student's agreement with the teacher and, where the SemanticKITTI
    scans lie beside the checkout, the sim-to-real check."""
    from terracld.cli.demo import default_real_kitti

    figures = readme_demo_figures(README.read_text())
    out = tmp_path / "demo"
    result = terracld_process("demo", "--out", out, "-q", timeout=3300)
    assert result.returncode == 0, result.stderr
    kitti = default_real_kitti()
    with_real = kitti is not None and kitti.is_dir()
    if not with_real:
        assert "4. skipped: no labelled SemanticKITTI scans" in result.stdout
    off = demo_figures_off(out / "experiment", figures, with_real)
    assert not off, f"demo figures off the README's by more than {DEMO_TOLERANCE}: {off}"


def test_demo_with_a_missing_real_data_folder(tmp_path: Path):
    result = terracld("demo", "--out", tmp_path / "demo", "--real-data", tmp_path / "none")
    assert_one_line_error(result, f"{tmp_path / 'none'}: --real-data: folder not found")
    assert not (tmp_path / "demo").exists()

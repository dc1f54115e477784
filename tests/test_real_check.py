"""The sim-to-real check on the three real labelled SemanticKITTI scans
(../shared/data/semantickitti-01-labelled): a tiny model's maps scored against their ground
truth, drawn, and added to a report as its own section, in report.md and report.html.

Skipped, with the reason, where that folder is absent. The model is trained for the test on
the same scans, in seconds; what is checked is the check's contract, not its scores.
"""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from conftest import tiny_settings
from terracld.config import TerraConfig, load_config
from terracld.errors import TerraError
from terracld.experiment.real_check import HEADING, real_check_section, run_real_check
from terracld.experiment.report import add_section, write_report
from test_report_html import check_html_report

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "semantickitti-01-labelled"
KITTI = REPO / "configs" / "kitti.yaml"
# a 12 m map: the HDL-64E's lowest beam meets the ground 3.7 m from the car
TINY = [*tiny_settings(epochs=2), "grid.size=12"]


@pytest.fixture(scope="module")
def data() -> Path:
    if not (DATA / "sequences" / "01" / "labels").is_dir():
        pytest.skip(f"the labelled SemanticKITTI scans are not at {DATA}")
    return DATA


@pytest.fixture(scope="module")
def platform() -> TerraConfig:
    return load_config(KITTI)


@pytest.fixture(scope="module")
def model(data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny model (12 m map, 3×3 patches, D = 8) trained for two epochs on the scans."""
    from terracld.data.factory import open_from_config
    from terracld.experiment.inputs import iter_frame_inputs
    from terracld.learning import step
    from terracld.learning.inputs import FrameInputs
    from terracld.learning.training import run_training

    cfg = load_config(KITTI, TINY)
    dataset = open_from_config(data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    frames = list(iter_frame_inputs(cfg, dataset, "01", [0, 1, 2], with_ground_truth=False))
    inputs = FrameInputs.of_frames(frames)
    out = tmp_path_factory.mktemp("tiny_model")
    with pytest.MonkeyPatch.context() as mp:  # the tiny_schedule fixture, for this module
        mp.setattr(step, "PROTOTYPE_SEED_EPOCH", 1)
        # the wheel tracks lie inside the scans' blind circle: no positive is observed
        run_training(cfg, inputs, out, torch.device("cpu"), allow_few_positives=True)
    return out / "model.pt"


@pytest.fixture(scope="module")
def check(model: Path, data: Path, platform: TerraConfig, tmp_path_factory):
    report = tmp_path_factory.mktemp("report")
    return report, run_real_check(model, data, report, platform)


def test_every_labelled_scan_is_scored_and_the_total_pools_their_cells(check) -> None:
    _, result = check
    assert result.sequence == "01"
    assert [f.index for f in result.frames] == [0, 1, 2]
    for s in [f.scores for f in result.frames] + [result.total]:
        assert s.n_scored > 0
        for value in (s.pa, s.miou, s.coverage):
            assert 0.0 <= value <= 1.0
    n = np.array([f.scores.n_scored for f in result.frames])
    assert result.total.n_scored == n.sum()
    # one confusion matrix over all scans: PA and coverage are the cell-weighted means
    for key in ("pa", "coverage"):
        per_frame = np.array([getattr(f.scores, key) for f in result.frames])
        assert getattr(result.total, key) == pytest.approx((per_frame * n).sum() / n.sum())


def test_the_picture_of_the_last_scan_lies_in_the_report_folder(check) -> None:
    report, result = check
    assert result.picture == "real/real_01_000002.png"
    assert (report / result.picture).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def write_small_report(folder: Path) -> Path:
    path = folder / "report.md"
    write_report(path, "a report", {"data": "a world"}, {}, [], "grid:\n  size: 40.0\n")
    return path


def test_the_section_is_in_report_md_and_html_once_before_the_configuration(check) -> None:
    report, result = check
    path = write_small_report(report)
    section = real_check_section(result, "a simulated meadow", "the KITTI car")
    add_section(path, section)
    add_section(path, section)  # written again: replaced, not repeated
    text = path.read_text()
    assert text.count(HEADING) == 1
    assert text.index(HEADING) < text.index("## Configuration")
    assert "trained on a simulated meadow" in text and "3 real labelled scans" in text
    assert "nothing was chosen" in text and "![real scan" in text
    assert f"| **all 3** | {result.total.pa:.4f} | {result.total.miou:.4f} |" in text
    html = path.with_suffix(".html").read_text()
    assert "sim-to-real check (not a benchmark)</h2>" in html
    assert 'src="data:image/png;base64,' in html  # the picture, embedded
    assert "<details><summary><strong>Configuration" in html
    check_html_report(path)  # the picture embedded as itself, every table row in the page


def test_a_model_whose_channels_these_scans_do_not_give_is_refused_in_one_line(
    model: Path, data: Path, platform: TerraConfig, tmp_path: Path
) -> None:
    run = tmp_path / "bev_run"
    shutil.copytree(model.parent, run)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    saved["terrain"]["kind"] = "s_bev"  # maps of other channels than the model reads
    (run / "config.yaml").write_text(yaml.safe_dump(saved))
    with pytest.raises(TerraError) as info:
        run_real_check(run / "model.pt", data, tmp_path, platform)
    message = str(info.value)
    assert "\n" not in message and "channels" in message and str(data) in message
    assert not (tmp_path / "real").exists()


def demo_step(experiment: Path, methods: list[str], source: Path | None) -> str:
    """Step 4 of ``terracld demo`` on ``experiment``; what it printed."""
    from rich.console import Console

    from terracld.cli.demo import real_kitti_step
    from terracld.experiment.protocol import no_progress

    out = io.StringIO()
    console = Console(file=out, width=400)
    real_kitti_step(console, experiment, TerraConfig(), methods, source, "a meadow", no_progress)
    return out.getvalue()


def test_the_demo_prints_the_scores_and_adds_the_section(
    model: Path, data: Path, tmp_path: Path
) -> None:
    experiment = tmp_path / "experiment"
    shutil.copytree(model.parent, experiment / "runs" / "cld")
    path = write_small_report(experiment)
    printed = demo_step(experiment, ["cld", "rule"], data)
    lines = [line for line in printed.splitlines() if line.startswith("  ")]
    assert [line.split(":")[0] for line in lines] == [
        "  real scan 000000",
        "  real scan 000001",
        "  real scan 000002",
        "  all 3 real scans of 01",
    ]
    assert all("PA " in line and "mIoU " in line and "coverage " in line for line in lines)
    assert HEADING in path.read_text() and HEADING[3:] in path.with_suffix(".html").read_text()
    assert (experiment / "real" / "real_01_000002.png").is_file()


def test_the_demo_skips_the_check_in_one_line_without_scans_or_without_our_method(
    tmp_path: Path,
) -> None:
    path = write_small_report(tmp_path)
    before = path.read_text()
    absent = demo_step(tmp_path, ["cld"], tmp_path / "no_such_folder")
    assert absent.startswith("4. skipped: no labelled SemanticKITTI scans")
    without = demo_step(tmp_path, ["rule", "ordae"], tmp_path)
    assert without.startswith("4. skipped: cld is not among --methods")
    assert len(absent.splitlines()) == len(without.splitlines()) == 1
    assert path.read_text() == before

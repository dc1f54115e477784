"""Real labelled drives (../shared/data/semantickitti-mini-sample: SemanticKITTI sequences 03
and 04, three scans each with their whole poses.txt): the path past the last scan labels the
cells it crosses, roles hold several sequences, and ``benchmark --real`` runs end to end.

Skipped, with the reason, where that folder is absent. The sequence lists and their errors need
no data. The benchmark runs a tiny model on 12 m maps; what is checked is its contract (rows,
per-sequence scores, the report), not its figures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import tiny_settings
from terracld.cli.main import app
from terracld.config import load_config
from terracld.data.factory import open_from_config
from terracld.errors import TerraError
from terracld.experiment.inputs import iter_frame_inputs
from terracld.experiment.split import Split, parse_sequences, role_name
from test_cli import assert_one_line_error, terracld

REPO = Path(__file__).resolve().parents[1]
MINI = REPO.parent / "shared" / "data" / "semantickitti-mini-sample"
KITTI = REPO / "configs" / "kitti.yaml"
# a 12 m map (the HDL-64E's lowest beam meets the ground 3.7 m from the car), a tiny model
TINY = [*tiny_settings(epochs=1), "grid.size=12", "learning.min_positives=5"]


@pytest.fixture(scope="module")
def mini() -> Path:
    if not (MINI / "sequences" / "03" / "labels").is_dir():
        pytest.skip(f"the real labelled drives are not at {MINI}")
    return MINI


def drives(root: Path, names: dict[str, str]) -> Path:
    """A dataset at ``root`` whose sequences are the mini sample's, linked: new name -> its own."""
    for new, old in names.items():
        target = root / "sequences" / new
        target.mkdir(parents=True)
        for entry in (MINI / "sequences" / old).iterdir():
            (target / entry.name).symlink_to(entry)
    return root


def test_sequence_lists_and_ranges():
    assert parse_sequences("00-05") == ("00", "01", "02", "03", "04", "05")
    assert parse_sequences("06,07") == ("06", "07")
    assert parse_sequences("00-02,05,01") == ("00", "01", "02", "05")
    assert parse_sequences("00000") == ("00000",)
    assert role_name(("00", "01", "02")) == "00-02" and role_name(("03", "07")) == "03,07"
    split = Split.of("00-05", "08-10", "06,07")
    assert split.roles() == {
        "training": ("00", "01", "02", "03", "04", "05"),
        "validation": ("06", "07"),
        "test": ("08", "09", "10"),
    }
    with pytest.raises(TerraError, match="sequence 05 is in the training and the test"):
        Split.of("00-05", "05-07")
    with pytest.raises(TerraError, match="runs backwards"):
        parse_sequences("05-03")
    with pytest.raises(TerraError, match="lacks"):
        Split.of("00", "11").check(["00", "01"], "DATA")


def test_the_path_past_the_last_scan_labels_the_cells_it_crosses(mini: Path):
    cfg = load_config(KITTI)
    dataset = open_from_config(mini, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    seq = dataset.sequence("03")
    assert seq.indices == [0, 1, 2]
    assert len(seq.poses) == 3 and len(seq.path_after) == 801 - 3  # the whole poses.txt
    (with_path,) = iter_frame_inputs(cfg, dataset, "03", [2], with_ground_truth=False)
    off = load_config(KITTI, ["labels.after_last_scan=false"])
    (scans_only,) = iter_frame_inputs(off, dataset, "03", [2], with_ground_truth=False)
    observed = with_path.features[-1] > 0
    # the scans alone never see the ground under the car; its later path runs into what they saw
    assert (scans_only.positive & observed).sum() == 0
    assert (with_path.positive & observed).sum() >= cfg.learning.min_positives
    assert scans_only.positive_after_scans == 0
    assert with_path.positive_after_scans == (with_path.positive & ~scans_only.positive).sum() > 0
    assert np.all(with_path.positive[scans_only.positive])  # the scans' own tracks stay
    # and what it labels is ground: the observed positives are traversable where labelled
    (gt,) = iter_frame_inputs(cfg, dataset, "03", [2], with_positive=False)
    known = with_path.positive & observed & (gt.levels != 255)
    assert known.sum() > 0 and (gt.levels[known] == 0).mean() >= 0.9


def test_real_benchmark_end_to_end(mini: Path, tmp_path: Path):
    data = drives(tmp_path / "data", {"03": "03", "13": "03", "04": "04", "14": "04"})
    out = tmp_path / "bench"
    args = ["benchmark", "--out", str(out), "--real", str(data), "--config", str(KITTI)]
    args += ["--train-seq", "03", "--val-seq", "13", "--test-seq", "04,14", "-q"]
    args += ["--methods", "cld,rule"]
    res = CliRunner().invoke(app, [*args, *(f"--set={s}" for s in TINY)])
    assert res.exit_code == 0, res.output
    table = json.loads((out / "real_benchmark.json").read_text())
    assert table["sequences"] == {"training": ["03"], "validation": ["13"], "test": ["04", "14"]}
    for name in ("cld", "rule"):
        row = table["rows"][name]
        assert row["frames"] == 6 and set(row["per_sequence"]) == {"04", "14"}
        # the two test sequences hold the same scans: the same scores, and so the total's
        one, two = row["per_sequence"]["04"], row["per_sequence"]["14"]
        assert one["miou"] == pytest.approx(two["miou"]) and one["frames"] == 3
        assert row["miou"] == pytest.approx(one["miou"])
    assert table["rows"]["cld"]["oracle_miou"] is not None
    assert "miou_ours_minus_rule" in table["ratios"]
    results = json.loads((out / "experiment" / "results.json").read_text())
    assert results["positives"]["after_last_scan"] > 0
    assert results["test_frames"][:1] == [["04", 0]]
    report = (out / "experiment" / "report.md").read_text()
    assert "## Real drives: the benchmark" in report and "| Ours (CLD) |" in report
    assert (out / "experiment" / "report.html").is_file()
    maps = sorted(p.name for p in (out / "experiment" / "maps").iterdir())
    assert maps == ["maps_04_000001.png", "maps_14_000001.png"]  # one a test sequence
    # a model trained elsewhere, applied unchanged: its row has the same shape
    from terracld.experiment.real_benchmark import sim_to_real

    cfg = load_config(KITTI, TINY)
    split = Split.of("03", "04,14", "13")
    model = out / "experiment" / "runs" / "cld" / "model.pt"
    row = sim_to_real(cfg, data, split, model, tmp_path / "check", lambda it, n, d: it)
    assert row["frames"] == 6 and set(row["per_sequence"]) == {"04", "14"}
    assert len(row["pictures"]) == 2


@pytest.mark.parametrize(
    ("roles", "message"),
    [
        (["--train-seq", "03", "--val-seq", "05", "--test-seq", "04"], "lacks"),
        (["--train-seq", "03", "--val-seq", "04", "--test-seq", "04"], "must not share"),
    ],
)
def test_real_benchmark_refuses_bad_roles(mini: Path, tmp_path: Path, roles, message):
    args = ["benchmark", "--out", tmp_path / "b", "--real", mini, "-q", *roles]
    assert_one_line_error(terracld(*args, "--config", KITTI), message)


def test_a_poses_file_shorter_than_its_scans_is_refused(mini: Path, tmp_path: Path):
    data = drives(tmp_path / "data", {"03": "03", "04": "04"})
    poses = data / "sequences" / "04" / "poses.txt"
    lines = poses.read_text().splitlines()[:2]
    poses.unlink()
    poses.write_text("\n".join(lines) + "\n")
    args = ["benchmark", "--out", tmp_path / "b", "--real", data, "-q", "--config", KITTI]
    args += ["--train-seq", "03", "--val-seq", "", "--test-seq", "04"]
    assert_one_line_error(terracld(*args), "poses.txt is short")
    assert not (tmp_path / "b" / "real_benchmark.json").exists()


def test_train_and_classes_take_several_sequences(mini: Path, tmp_path: Path):
    run = tmp_path / "run"
    sets = [f"--set={s}" for s in TINY]
    common = [str(mini), "--seq", "03-04", "--config", str(KITTI), "-q", *sets]
    res = CliRunner().invoke(app, ["train", *common, "--out", str(run), "--no-student"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (run / "maps").iterdir()) == ["03", "04"]  # each its own
    assert len(list((run / "maps" / "04").glob("F_*.npz"))) == 3
    log = (run / "log.csv").read_text().splitlines()
    assert len(log) == 2  # one epoch, trained on the key frames of both drives
    out = tmp_path / "classes"
    res = CliRunner().invoke(
        app, ["classes", str(run / "model.pt"), "--data", *common, "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "03:0" in (out / "classes.md").read_text()
    assert (out / "maps" / "03").is_dir() and (out / "maps" / "04").is_dir()

"""The experiment runner, ablations and report on a tiny simulated world."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from terracld.config import load_config
from terracld.experiment import methods as methods_module
from terracld.experiment.ablation import GROUPS, run_ablations
from terracld.experiment.ablation_report import ablation_table
from terracld.experiment.benchmark import QUICK
from terracld.experiment.method import Method
from terracld.experiment.protocol import run_experiment, write_experiment
from terracld.experiment.report import methods_table
from terracld.experiment.split import Split

# the tiny model of `terracld benchmark --quick` (one epoch, D = 8, one block)
TINY = list(QUICK.overrides)


def test_experiment_scores_every_method_and_writes_the_outputs(tiny_world: Path, tmp_path: Path):
    config = load_config(overrides=TINY)
    result = run_experiment(
        config,
        tiny_world,
        Split.of("00000", "00001", test_frames="0:16:4"),
        ["rule", "cld"],
        work_dir=tmp_path / "runs",
    )
    assert [k.index for k in result.train_frames] == [0, 8, 15]
    assert [k.index for k in result.test_frames] == [0, 4, 8, 12]
    metrics = write_experiment(result, config, tmp_path, {})
    for name in ("rule", "cld"):
        saved = json.loads((tmp_path / name / "metrics.json").read_text())
        assert {"method", "pa", "miou", "iou", "coverage", "frames"} <= set(saved)
        assert set(saved["iou"]) == {"traversable", "risky", "non_traversable"}
        assert saved["frames"] == 4 and 0.0 <= saved["pa"] <= 1.0
        assert saved == json.loads(json.dumps(metrics[name]))
        confusion = np.asarray(saved["confusion"])
        assert saved["pa"] == pytest.approx(np.trace(confusion[:, :3]) / confusion.sum())
    assert (tmp_path / "runs" / "cld" / "model.pt").is_file()  # the training run
    assert sorted(p.name for p in (tmp_path / "maps").iterdir())
    assert (tmp_path / "config.yaml").is_file()


def test_ground_truth_reaches_only_the_upper_bound(tiny_world: Path, tmp_path: Path, monkeypatch):
    seen = {}

    class Spy(Method):
        name = "spy"

        def fit(self, frames):
            seen["levels"] = [f.levels for f in frames]
            seen["positive"] = [f.positive for f in frames]

        def predict(self, frame):
            return np.zeros_like(frame.levels)

    real = methods_module.make_method
    monkeypatch.setattr(
        "terracld.experiment.protocol.make_method",
        lambda name, cfg, work_dir=None: Spy() if name == "spy" else real(name, cfg, work_dir),
    )
    config = load_config(overrides=TINY)
    run_experiment(config, tiny_world, Split.of("00000", "00001", test_frames="0"), ["spy"])
    assert all(levels is None for levels in seen["levels"])
    assert any(p.any() for p in seen["positive"])
    for bound in ("supervised", "supervised_net"):
        split = Split.of("00000", "00001", test_frames="0")
        run_experiment(config, tiny_world, split, ["spy", bound])
        assert all(levels is None for levels in seen["levels"])  # even beside an upper bound


def test_ablations_share_the_default_run(tmp_path: Path):
    calls = []

    def fake(cfg, folder):
        calls.append((cfg.terrain.kind, cfg.model.encoder, cfg.learning.loss, cfg.learning.k))
        return {"pa": 0.5, "miou": 0.25}

    table = run_ablations(load_config(), ["input", "encoder", "loss", "k"], fake, tmp_path)
    assert len(calls) == len(set(calls)) == 2 + 2 + 2 + 1 + 7  # the default once, K=12 shared
    assert set(table) == {"input", "encoder", "loss", "k"}
    assert list(table["k"]) == [name for name, _ in GROUPS["k"]]
    assert json.loads((tmp_path / "ablation.json").read_text()) == table
    text = ablation_table(table, {"input": "full", "encoder": "lw_transformer", "loss": "sum"})
    assert "| S-BEV | LW-Transformer | L_sum | 0.5000 | 0.2500 | 0.6477 | 0.3816 |" in text
    assert text.count("\n") == 1 + 7  # header, rule, 7 rows as in the paper's Table I


def test_methods_table_has_the_papers_columns():
    m = {
        "pa": 0.9,
        "miou": 0.6,
        "coverage": 1.0,
        "iou": {"traversable": 0.9, "risky": 0.3, "non_traversable": 0.6},
    }
    text = methods_table({"cld": m, "rule": m})
    assert text.index("Rule-based") < text.index("Ours (CLD)")
    assert "| 0.8951 | 0.6759 |" in text and "| 0.8239 | 0.5382 |" in text


def test_cli_experiment_and_its_errors(tiny_world: Path, tmp_path: Path):
    from conftest import run_terracld

    run = [
        "experiment",
        "--data",
        str(tiny_world),
        "--train-seq",
        "00000",
        "--test-seq",
        "00001",
        "--test-frames",
        "0:16:8",
        "-q",
    ]
    sets = [arg for s in TINY for arg in ("--set", s)]
    ok = run_terracld(*run, "--method", "rule", "--out", tmp_path / "a", *sets)
    assert ok.returncode == 0, ok.stderr
    saved = json.loads((tmp_path / "a" / "metrics.json").read_text())  # one method: OUT/
    assert saved["method"] == "rule" and saved["frames"] == 2
    report = (tmp_path / "a" / "report.md").read_text()
    assert report.count("| Rule-based |") == 2  # its row of the table, and of the oracle's
    # An ablation's tables and K plot go into an experiment's report.
    abl = tmp_path / "abl"
    abl.mkdir()
    k_rows = {f"k{k}": {"pa": 0.5 + k / 100, "miou": 0.25 + k / 100} for k in (2, 4)}
    (abl / "ablation.json").write_text(json.dumps({"loss": {"cls": k_rows["k2"]}, "k": k_rows}))
    with_abl = run_terracld(
        *[*run, "--method", "rule", "--out", str(tmp_path / "c"), "--ablation", str(abl), *sets]
    )
    assert with_abl.returncode == 0, with_abl.stderr
    report = (tmp_path / "c" / "report.md").read_text()
    assert "| 4 | 0.5400 | 0.2900 |" in report and "| F | LW-Transformer | L_cls | 0.5200" in report
    assert (tmp_path / "c" / "k_plot.png").stat().st_size > 0
    (abl / "ablation.json").write_text(json.dumps({"k": {"k2": {"pa": "high"}}}))
    broken = run_terracld(*run, "--out", tmp_path / "d", "--ablation", abl)
    assert broken.returncode == 2 and "Traceback" not in broken.stderr
    assert "ablation.json: k/k2: no PA and mIoU figures" in broken.stderr
    assert not (tmp_path / "d").exists()  # refused before anything ran
    bad = run_terracld(*run, "--method", "magic", "--out", tmp_path / "b")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "unknown method 'magic'" in bad.stderr


def test_cell_majority_class_ignores_void_and_marks_empty_cells():
    from terracld.experiment.tsne import cell_majority_class
    from terracld.mapping.grid import LocalGrid

    grid = LocalGrid(0.0, 0.0, 1.0, 3)
    xy = np.array([[0.5, 0.5], [0.5, 0.5], [0.6, 0.5], [1.5, 1.5], [2.5, 2.5]])
    labels = np.array([3, 4, 4, 0, 19], np.uint16)  # grass, tree, tree, void, bush
    expected = np.full((3, 3), -1)
    expected[0, 0], expected[2, 2] = 4, 19
    np.testing.assert_array_equal(cell_majority_class(xy, labels, grid, ignore=(0,)), expected)


def test_an_interrupted_ablation_continues_where_it_stopped(tmp_path: Path):
    from terracld.config import write_resolved_config

    calls = []

    def fake(cfg, folder):
        calls.append(cfg.learning.loss)
        metrics = {"pa": 0.5, "miou": 0.25}
        write_resolved_config(cfg, folder)
        (folder / "metrics.json").write_text(json.dumps(metrics))
        return metrics

    first = run_ablations(load_config(), ["loss"], fake, tmp_path)
    assert calls == ["cont", "cls", "sum"]
    again = run_ablations(load_config(), ["loss"], fake, tmp_path)
    assert calls == ["cont", "cls", "sum"] and again == first  # nothing rerun
    changed = run_ablations(load_config(overrides=["learning.lr=0.01"]), ["loss"], fake, tmp_path)
    assert len(calls) == 6 and set(changed) == {"loss"}  # another config: run again

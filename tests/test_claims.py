"""The README's main claims, each as a property of a run on a small simulated world:

- ours (``cld``) scores above the rule-based baseline (``rule``) on the validation route and on
  the test route;
- ground truth never reaches our model or its level policy: rewriting every label of the
  training and validation routes leaves the model, its class → level table and the test
  route's maps as they are, and moves only the validation scores.

The README's own figures (the full demo) are checked against a run of the demo in
``tests/test_cli.py``.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from terracld.config import load_config
from terracld.data.ontology import RELLIS3D
from terracld.evaluation.metrics import N_LEVELS, ConfusionMatrix
from terracld.experiment.benchmark import QUICK
from terracld.experiment.protocol import run_experiment
from terracld.experiment.split import Split

# the tiny model of `terracld benchmark --quick` (one epoch, D = 8, one block), no student
TINY = [*QUICK.overrides, "distill.with_training=false"]
TRAIN, VAL, TEST = "00000", "00001", "00002"
TEST_FRAMES = "0:16:2"  # every 2nd scan of the 16-scan test route; validation: every 5th

# Ours is above the rule by at least this much mIoU on each route of the tiny world. There the
# rule calibrates its cost on a short, smooth drive and calls most of the terrain beside it
# risky or non-traversable, while our classes keep it traversable; the margin stays well under
# the gap that this world and its neighbours of other seeds show, so that an ordinary change of
# digits does not trip it and a method of ours that loses its edge does.
MARGIN_OVER_RULE = 0.15


def best_constant_miou(confusion: ConfusionMatrix) -> float:
    """The mIoU of the best map that gives every scored cell one and the same level."""
    per_level = confusion.counts.sum(axis=1)
    best = -1.0
    for level in range(N_LEVELS):
        counts = np.zeros_like(confusion.counts)
        counts[:, level] = per_level
        best = max(best, ConfusionMatrix(counts).scores().miou)
    return best


@pytest.mark.timeout(300)  # about twenty seconds on a 2-core CPU
def test_ours_beats_the_rule_on_the_validation_and_the_test_route(
    tiny_world_3: Path, tmp_path: Path
):
    """Ours scores at least MARGIN_OVER_RULE mIoU above the rule-based baseline on the
    validation route (where every choice is made) and on the test route (scored only), and
    above any constant map there: the edge over the rule is not the rule failing alone."""
    config = load_config(tiny_world_3 / "world_config.yaml", TINY)
    split = Split.of(TRAIN, TEST, VAL, None, None, TEST_FRAMES)
    result = run_experiment(
        config, tiny_world_3, split, ["cld", "rule"], n_figures=0, work_dir=tmp_path / "runs"
    )
    assert len(result.val_frames) == 4 and len(result.test_frames) == 8
    for route, scored in (("validation", result.validation), ("test", result.methods)):
        ours = scored["cld"].confusion.scores().miou
        rule = scored["rule"].confusion.scores().miou
        constant = best_constant_miou(scored["rule"].confusion)  # the same scored cells
        assert ours >= rule + MARGIN_OVER_RULE, (
            f"{route} route: ours mIoU {ours:.4f}, rule {rule:.4f}: "
            f"under the margin {MARGIN_OVER_RULE}"
        )
        assert ours > constant, f"{route} route: ours {ours:.4f}, a constant map {constant:.4f}"


# --- ground truth never reaches our model -------------------------------------------------

LABEL_DIR = "os1_cloud_node_semantickitti_label_id"


def rewrite_every_label(seq: Path) -> int:
    """Move every point's semantic id to the next id of the RELLIS-3D ontology (the last to
    the first; instance ids kept), so that no label keeps its class; the labels rewritten."""
    ids = np.array(sorted(RELLIS3D), np.uint32)
    following = np.zeros(1 << 16, np.uint32)
    following[ids] = np.roll(ids, -1)
    n = 0
    for path in sorted((seq / LABEL_DIR).glob("*.label")):
        raw = np.fromfile(path, np.uint32)
        semantic = raw & 0xFFFF
        assert np.isin(semantic, ids).all(), f"{path}: ids outside the ontology"
        moved = following[semantic]
        assert (moved != semantic).all()
        ((raw & ~np.uint32(0xFFFF)) | moved).astype(np.uint32).tofile(path)
        n += raw.size
    return n


def rewrite_route_truth(folder: Path) -> None:
    """Add one to every number of the simulator's truth of one route (its true poses, route
    and path)."""
    for path in sorted(folder.iterdir()):
        if path.suffix == ".npy":
            array = np.load(path)
            np.save(path, array + np.asarray(1, array.dtype))
        elif path.suffix == ".txt":
            np.savetxt(path, np.loadtxt(path, ndmin=2) + 1.0, fmt="%.9e")


def terracld(*args: object) -> subprocess.CompletedProcess:
    from conftest import run_terracld

    return run_terracld(*args)


def run_cld(data: Path, out: Path) -> dict[str, Any]:
    """``terracld experiment`` of our method alone (training route 00000, choices and scores
    on validation route 00001, test route 00002), then ``terracld predict`` of its model on
    the test route into ``OUT/predicted``; the experiment's metrics.json."""
    sets = [arg for s in TINY for arg in ("--set", s)]
    result = terracld(
        "experiment", "--data", data, "--train-seq", TRAIN, "--val-seq", VAL,
        "--test-seq", TEST, "--test-frames", TEST_FRAMES, "--method", "cld", "--out", out,
        "--config", data / "world_config.yaml", "--no-tsne", "-q", *sets,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    predicted = terracld(
        "predict", data, "--seq", TEST, "--frames", TEST_FRAMES, "--model",
        out / "runs" / "cld" / "model.pt", "--out", out / "predicted",
        "--config", data / "world_config.yaml", "-q",
    )  # fmt: skip
    assert predicted.returncode == 0, predicted.stderr
    return json.loads((out / "metrics.json").read_text())


def levels_file_text(model: Path, data: Path, where: Path) -> str:
    """The levels file ``terracld classes --config DATA/world_config.yaml`` writes for
    ``model`` (its class → level table with the statistics each level came from), written
    into ``where``."""
    from terracld.learning.model_settings import with_model_settings
    from terracld.learning.predictor import Predictor
    from terracld.levels.file import write_levels_file
    from terracld.levels.report import class_rows

    config = load_config(data / "world_config.yaml", TINY)
    predictor = Predictor.load(model, with_model_settings(config, model))
    rows = class_rows(predictor.record.class_statistics, predictor.levels, predictor.policy.lines)
    write_levels_file(where, predictor.levels, rows, model=str(model))
    return where.read_text()


def assert_same(a: Any, b: Any, where: str = "model.pt") -> None:
    """``a`` and ``b`` hold the same values: tensors and arrays element by element exactly
    (with their dtypes and shapes), NaN equal to NaN."""
    import torch

    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), f"{where}: keys differ"
        for key in a:
            assert_same(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), f"{where}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor), where
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{tuple(a.shape)}"
        equal = bool(torch.equal(a, b))
        assert equal, f"{where}: values differ"
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where, strict=True)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), f"{where}: {a!r} != {b!r}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def files_under(root: Path, folder: str) -> list[Path]:
    """The files under ``root/folder``, relative to ``root``, but for the build timings of the
    feature maps (``maps/summary.json``: wall-clock milliseconds)."""
    found = (p.relative_to(root) for p in (root / folder).rglob("*") if p.is_file())
    return sorted(p for p in found if p.parts[-2:] != ("maps", "summary.json"))


@pytest.mark.timeout(400)  # two experiments and predictions: under a minute on a 2-core CPU
def test_ground_truth_of_training_and_validation_never_reaches_our_model(
    tiny_world_3: Path, tmp_path: Path
):
    """Our model, its class → level table and its maps of the test route are the same whether
    the training and validation routes carry their labels or labels of other classes; the
    validation scores, which read those labels, are not."""
    import torch

    data, out = tmp_path / "data", tmp_path / "out"
    shutil.copytree(tiny_world_3, data)
    # Both runs read the same data folder and write into the same folder (the first run's
    # output is moved aside), so paths recorded in the outputs are the same in both.
    as_is = run_cld(data, out)
    as_is_levels = levels_file_text(out / "runs" / "cld" / "model.pt", data, tmp_path / "a.yaml")
    out.rename(tmp_path / "as_is")
    first = tmp_path / "as_is"

    for seq in (TRAIN, VAL):
        assert rewrite_every_label(data / seq) > 0
        rewrite_route_truth(data / "truth" / seq)
    relabelled = run_cld(data, out)
    relabelled_levels = levels_file_text(
        out / "runs" / "cld" / "model.pt", data, tmp_path / "b.yaml"
    )

    # model.pt: the same bytes, hence the same tensors and the same record.
    def load(folder: Path) -> dict[str, Any]:
        path = folder / "runs" / "cld" / "model.pt"
        return torch.load(path, map_location="cpu", weights_only=False)

    model_path = Path("runs") / "cld" / "model.pt"
    assert (first / model_path).read_bytes() == (out / model_path).read_bytes(), "model.pt"
    model_a, model_b = load(first), load(out)
    assert_same(model_a["state_dict"], model_b["state_dict"], "model.pt/state_dict")
    # The class → level table: the model's own, the policy's, and the levels file.
    assert model_a["levels"] == model_b["levels"]
    assert model_a["level_policy"]["levels"] == model_b["level_policy"]["levels"]
    assert as_is_levels == relabelled_levels and "level: traversable" in as_is_levels
    # The training run's cell tables, the test route's scored cells and maps, and every file
    # `terracld predict` writes for the test route (its maps' build timings aside), byte for
    # byte.
    for name in ("runs/cld/key_cells.npz", "runs/cld/driven_cells.npz", "cells_test.npz"):
        assert (first / name).read_bytes() == (out / name).read_bytes(), name
    for folder in ("maps", "predicted"):
        files = files_under(first, folder)
        assert files == files_under(out, folder)
        assert any(p.suffix == ".png" for p in files), folder
        for name in files:
            assert (first / name).read_bytes() == (out / name).read_bytes(), name
    assert len(list((out / "predicted").glob("*.npz"))) == 8  # one map a test frame
    for key in ("pa", "miou", "iou", "coverage", "frames", "confusion", "oracle"):
        assert_same(as_is[key], relabelled[key], f"metrics.json/{key}")
    # The rewritten labels reach the scorer: the validation route's confusion matrix moves.
    assert as_is["validation"]["frames"] == relabelled["validation"]["frames"] == 4
    assert as_is["validation"]["confusion"] != relabelled["validation"]["confusion"]

"""``terracld experiment``: build, label, train or fit, predict, score: the runner that owns I/O.

1. Key frames of the training sequence (``--train-frames``, or ``learning.key_frames`` spread
   along it): F_t from the terrain model, G_p from the wheels' tracks.
2. Each method is fitted on those (ground truth is computed for the training frames only when
   the supervised upper bound is asked for, and is given to that method alone).
3. Every test frame (``--test-frames``, default all): F_t, the ground truth from the test
   sequence's labels, each method's level map, one confusion matrix per method.
4. ``OUT/[METHOD/]metrics.json`` per method, maps of a few test frames side by side, the resolved
   configuration, and ``OUT/results.json`` with everything the report needs.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from terracld.config import TerraConfig, write_resolved_config
from terracld.data.factory import open_from_config
from terracld.data.selection import parse_selection
from terracld.evaluation.metrics import ConfusionMatrix
from terracld.experiment.inputs import FrameData, iter_frame_inputs
from terracld.experiment.methods import make_method
from terracld.io import atomic_write_text
from terracld.learning.inputs import spread_key_frames
from terracld.picture import yaw_of

log = logging.getLogger("terracld.experiment")

Progress = Callable[[Iterable, int, str], Iterable]


def no_progress(items: Iterable, total: int, description: str) -> Iterable:
    return items


@dataclass
class MethodResult:
    name: str
    confusion: ConfusionMatrix = field(default_factory=ConfusionMatrix)
    fit_s: float = 0.0
    predict_ms: list[float] = field(default_factory=list)

    def metrics(self, frames: list[int]) -> dict[str, Any]:
        s = self.confusion.scores()
        return {
            "method": self.name,
            "pa": s.pa,
            "miou": s.miou,
            "iou": {
                "traversable": s.traversable,
                "risky": s.risky,
                "non_traversable": s.non_traversable,
            },
            "coverage": s.coverage,
            "frames": len(frames),
            "scored_cells": s.n_scored,
            "confusion": self.confusion.counts.tolist(),
            "fit_seconds": self.fit_s,
            "predict_ms_median": float(np.median(self.predict_ms)) if self.predict_ms else None,
        }


@dataclass
class ExperimentResult:
    methods: dict[str, MethodResult]
    train_frames: list[int]
    test_frames: list[int]
    figure_frames: dict[int, dict[str, np.ndarray]]  # frame -> {"gt" | method: level map}
    figure_grids: dict[int, Any]
    figure_inputs: dict[int, FrameData]  # the inputs of the figure frames (for the t-SNE)
    fitted: dict[str, Any]  # method name -> the fitted method object
    figure_yaws: dict[int, float] = field(default_factory=dict)  # rad, vehicle heading


def choose_frames(indices: list[int], spec: str | None, default_count: int | None) -> list[int]:
    if spec is not None:
        return parse_selection(spec, indices)
    if default_count is not None:
        return spread_key_frames(indices, default_count)
    return sorted(indices)


def run_experiment(
    config: TerraConfig,
    data: Path,
    train_seq: str,
    test_seq: str,
    methods: list[str],
    train_frames: str | None = None,
    test_frames: str | None = None,
    n_figures: int = 3,
    progress: Progress = no_progress,
    work_dir: Path | None = None,
) -> ExperimentResult:
    """Fit ``methods`` on the training drive and score them on the test frames."""
    dataset = open_from_config(
        data, config.data, config.ground_truth, config.vehicle.body_to_lidar()
    )
    train = dataset.sequence(train_seq)
    test = dataset.sequence(test_seq)
    if not test.has_labels:
        from terracld.errors import InputError

        raise InputError(test.path, "has no labels: the test sequence is scored against them")
    keys = choose_frames(train.indices, train_frames, config.learning.key_frames)
    tests = choose_frames(test.indices, test_frames, None)
    need_train_gt = "supervised" in methods
    fitted = {
        name: make_method(name, config, None if work_dir is None else work_dir / name)
        for name in methods
    }
    results = {name: MethodResult(name) for name in methods}

    train_inputs: list[FrameData] = list(
        progress(
            iter_frame_inputs(config, dataset, train_seq, keys, with_ground_truth=need_train_gt),
            len(keys),
            f"key frames of {train_seq}",
        )
    )
    if not any(f.positive.any() for f in train_inputs):
        from terracld.errors import TerraError

        raise TerraError(
            f"no positive cell in the key frames of {train_seq}: did the vehicle move?"
        )
    for name, method in fitted.items():
        tic = time.perf_counter()
        log.info("fitting %s", name)
        # Ground truth goes to the supervised upper bound alone, never to a learner of ours.
        frames = (
            train_inputs
            if name == "supervised"
            else [replace(f, levels=None) for f in train_inputs]
        )
        try:
            method.fit(frames)
        except ValueError as exc:  # the method cannot learn from these frames
            from terracld.errors import TerraError

            raise TerraError(f"{name} on {train_seq}: {exc}") from None
        results[name].fit_s = time.perf_counter() - tic
    del train_inputs

    figure_at = set(spread_key_frames(tests, n_figures)) if n_figures else set()
    figures: dict[int, dict[str, np.ndarray]] = {}
    grids: dict[int, Any] = {}
    kept: dict[int, FrameData] = {}
    frames_iter = iter_frame_inputs(config, dataset, test_seq, tests, with_positive=False)
    for frame in progress(frames_iter, len(tests), f"test frames of {test_seq}"):
        maps = {"gt": frame.levels}
        for name, method in fitted.items():
            tic = time.perf_counter()
            pred = method.predict(frame)
            results[name].predict_ms.append((time.perf_counter() - tic) * 1e3)
            results[name].confusion.update(frame.levels, pred)
            maps[name] = pred
        if frame.index in figure_at:
            figures[frame.index] = maps
            grids[frame.index] = frame.grid
            kept[frame.index] = frame
    yaws = {}
    if test.poses is not None:
        t_bl_inv = np.linalg.inv(config.vehicle.body_to_lidar())
        yaws = {t: yaw_of(test.poses[t] @ t_bl_inv) for t in figures}
    return ExperimentResult(results, keys, tests, figures, grids, kept, fitted, yaws)


def write_experiment(
    result: ExperimentResult, config: TerraConfig, out_dir: Path, meta: dict[str, Any]
) -> dict[str, dict[str, Any]]:
    """``metrics.json`` per method (in ``OUT`` for one method, ``OUT/METHOD`` for several),
    ``results.json``, ``config.yaml`` and the side-by-side maps."""
    from terracld.experiment.figures import render_side_by_side

    out_dir.mkdir(parents=True, exist_ok=True)
    write_resolved_config(config, out_dir)
    single = len(result.methods) == 1
    metrics = {}
    for name, res in result.methods.items():
        m = res.metrics(result.test_frames)
        metrics[name] = m
        target = out_dir if single else out_dir / name
        atomic_write_text(target / "metrics.json", json.dumps(m, indent=2) + "\n")
    for index, maps in result.figure_frames.items():
        render_side_by_side(
            out_dir / "maps" / f"maps_{index:06d}.png",
            maps,
            result.figure_grids[index],
            f"test frame {index}",
            vehicle_yaw=result.figure_yaws.get(index),
        )
    summary = {
        **meta,
        "train_frames": result.train_frames,
        "test_frames": result.test_frames,
        "metrics": metrics,
        "figures": [f"maps/maps_{i:06d}.png" for i in sorted(result.figure_frames)],
    }
    atomic_write_text(out_dir / "results.json", json.dumps(summary, indent=2) + "\n")
    return metrics

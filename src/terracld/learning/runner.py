"""Training and prediction runs: config + inputs in, files in a folder out (kiss-icp's pipeline).

``run_training`` writes ``OUT/config.yaml``, ``OUT/log.csv``, ``OUT/checkpoint.pt`` (each
epoch, atomically) and ``OUT/model.pt`` (the learner, the class -> level table and the class
statistics behind it). ``predict_frame`` turns one F_t into class, level and confidence maps.
"""

from __future__ import annotations

import logging
import weakref
from pathlib import Path
from typing import Any

import numpy as np
import torch

from terracld.config import config_to_yaml, write_resolved_config
from terracld.errors import InputError, TerraError
from terracld.learning import distributed as dist
from terracld.learning.build import learner_args, make_learner, make_store
from terracld.learning.checkpoint import save_model
from terracld.learning.inputs import FrameInputs, spread_key_frames
from terracld.learning.predict import classes_and_confidence, predict_probabilities
from terracld.learning.trainer import Progress, Trainer, settings_from_config
from terracld.levels.drive import DriveLimit, drive_limit
from terracld.levels.evidence import CellTable, frame_cells
from terracld.levels.file import explicit_levels
from terracld.levels.fit import LevelPolicy, fit_policy
from terracld.levels.policy import Lines, table_lut
from terracld.model.transformer import LWTransformer

_COMPILED: weakref.WeakKeyDictionary[torch.nn.Module, Any] = weakref.WeakKeyDictionary()

logger = logging.getLogger("terracld.learning")


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def class_from(learning: Any) -> str:
    if learning.predict_class_from != "auto":
        return learning.predict_class_from
    return "prototypes" if learning.loss == "cont" or learning.refit != "none" else "classifier"


def run_training(
    cfg: Any,
    inputs: FrameInputs,
    out_dir: Path,
    device: torch.device,
    resume: bool = False,
    progress: Progress | None = None,
) -> tuple[torch.nn.Module, dict[str, Any]]:
    """Train on the key frames of ``inputs``; the learner and the metadata saved with it."""
    from terracld.labels.dataset import make_window_dataset

    check_positives(cfg, inputs, out_dir)
    if resume and not (out_dir / "checkpoint.pt").exists():
        raise InputError(
            out_dir / "checkpoint.pt", "not found: nothing to resume (train without --resume)"
        )
    if dist.rank() == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        saved = out_dir / "config.yaml"
        if resume and saved.exists() and saved.read_text() != config_to_yaml(cfg):
            raise TerraError(f"{saved}: --resume with another configuration than the run's")
        write_resolved_config(cfg, out_dir)
    dataset = make_window_dataset(inputs.features, inputs.positives, inputs.channels, cfg)
    torch.manual_seed(cfg.learning.seed)
    args = learner_args(cfg, inputs.features[0].shape[0], inputs.channels)
    core = make_learner(**args)
    fit_token_scale(core, inputs.features, cfg.patch.m)
    store = make_store(np.stack(inputs.positives), cfg.learning.k, cfg.learning.label_pool)
    settings = settings_from_config(cfg.learning, cfg.patch)
    trainer = Trainer(core, store, dataset, settings, device, out_dir, progress)
    if resume:
        trainer.resume(out_dir / "checkpoint.pt")
    log = trainer.run()
    if cfg.learning.refit == "kmeans":
        refit(core, inputs, cfg)
    meta: dict[str, Any] = {
        "learner_args": args,
        "channels": list(inputs.channels),
        "patch": cfg.patch.m,
        "window": cfg.patch.w,
        "tau": cfg.learning.tau,
        "class_from": class_from(cfg.learning),
        "key_frames": inputs.frames,
        "log": log,
    }
    key, driven, limit = key_cells(core, meta, inputs, cfg)
    k = cfg.learning.k
    mapping = None if cfg.levels.mapping is None else explicit_levels(cfg.levels.mapping, k)
    fit = fit_policy(key, driven, k, cfg.vehicle, cfg.levels, limit, mapping)
    meta.update(
        levels=fit.policy.levels,
        class_statistics=fit.statistics(),
        level_policy=fit.policy.as_dict(),
        drive_limit=None if limit is None else limit.as_dict(),
    )
    if fit.policy.off is not None and dist.rank() == 0:
        logger.warning("%s: %s", out_dir, fit.policy.off)
    if dist.rank() == 0:
        key.save(out_dir / "key_cells.npz")
        driven.save(out_dir / "driven_cells.npz")
        save_model(out_dir / "model.pt", core, meta)
    return core, meta


def key_cells(
    core: torch.nn.Module, meta: dict[str, Any], inputs: FrameInputs, cfg: Any
) -> tuple[CellTable, CellTable, DriveLimit | None]:
    """The observed cells of ``levels.stats_frames`` key frames (spread) with their predicted
    classes, the observed driven cells of every key frame, and the drive limit; the cells carry
    their cost over the drive's threshold (``levels/evidence.py``)."""
    limit = drive_limit(inputs.features, inputs.positives, inputs.channels)
    picks = spread_key_frames(range(len(inputs.frames)), cfg.levels.stats_frames)
    key = []
    for i in picks:
        f = inputs.features[i]
        cls = predict_frame(core, meta, f, cfg)[0]
        key.append(frame_cells(f, inputs.channels, cls, f[-1] > 0, limit, inputs.positives[i]))
    none = np.full(inputs.features[0].shape[1:], 255, np.uint8)
    driven = [
        frame_cells(f, inputs.channels, none, np.asarray(p, bool) & (f[-1] > 0), limit, p)
        for f, p in zip(inputs.features, inputs.positives, strict=True)
    ]
    return CellTable.concat(key), CellTable.concat(driven), limit


def refit(core: torch.nn.Module, inputs: FrameInputs, cfg: Any) -> None:
    """``learning.refit = kmeans``: the prototypes refitted to the trained encoder over
    ``learning.refit_frames`` key frames (learning/refit.py); every rank the same."""
    from terracld.learning.refit import consensus_refit, key_frame_tokens

    lc = cfg.learning
    picks = spread_key_frames(range(len(inputs.frames)), lc.refit_frames)
    z, positive = key_frame_tokens(
        core,
        [inputs.features[i] for i in picks],
        [inputs.positives[i] for i in picks],
        cfg.patch.m,
        cfg.patch.w,
        cfg.patch.dense_stride,
        lc.predict_chunk,
    )
    if len(z) < lc.k:
        logger.warning("prototypes kept as trained: %d key-frame tokens, K = %d", len(z), lc.k)
        return
    generator = torch.Generator().manual_seed(lc.seed)
    psi = consensus_refit(z, positive, lc.k, generator, lc.refit_iters, lc.refit_restarts)
    core.prototypes.copy_(psi.to(core.prototypes))
    logger.info("prototypes refitted to the trained encoder over %d tokens", len(z))


def check_positives(cfg: Any, inputs: FrameInputs, out_dir: Path) -> None:
    """Refuse (or with ``learning.positives_check=warn``, warn) when the key frames hold too
    few valid positive tokens to learn class 0 from (learning/preflight.py)."""
    from terracld.learning.preflight import count_positives, positives_problem

    count = count_positives(inputs.features, inputs.positives, cfg.patch.require_observed_centre)
    problem = positives_problem(count, cfg.learning.min_positives)
    if problem is None:
        return
    source = inputs.source or out_dir
    if cfg.learning.positives_check == "warn":
        logger.warning("%s: %s", source, problem)
        return
    raise InputError(source, problem + " (--allow-few-positives to train anyway)")


def fit_token_scale(core: torch.nn.Module, features: list[np.ndarray], m: int) -> None:
    """The token input's channel scales from the key frames' patches (model/token_input.py):
    every whole patch of each key frame's tiling at phase 0."""
    from terracld.model.token_input import TokenInput
    from terracld.model.windows import patchify

    if not isinstance(core.token_input, TokenInput):
        return
    n = features[0].shape[-1] // m * m
    x = torch.from_numpy(np.stack([f[:, :n, :n] for f in features]))  # (F, C, n', n')
    core.token_input.fit_scale(patchify(x, m))  # (F, (n'/M)², C·M·M)


def predict_frame(
    core: torch.nn.Module,
    meta: dict[str, Any],
    features: np.ndarray,
    cfg: Any,
    known: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(n, n)`` uint8 classes (255 outside ``known``) and float32 confidence of one F_t.

    ``known: (n, n)`` bool, the cells to classify; default the observed cells (last channel).
    """
    x = torch.from_numpy(np.ascontiguousarray(features))
    probs = frame_probabilities(core, meta, x, cfg)
    return classes_and_confidence(probs, x[-1] if known is None else torch.from_numpy(known))


def frame_probabilities(
    core: torch.nn.Module,
    meta: dict[str, Any],
    x: torch.Tensor,
    cfg: Any,
    stride: int | None = None,
) -> torch.Tensor:
    """``(n, n, K)`` class probabilities of one F_t ``x: (C, n, n)`` at ``stride`` (default
    ``patch.dense_stride``), with the model's class source unless the configuration names one."""
    blocks = None
    if cfg.learning.predict_compile and isinstance(core.encoder_q, LWTransformer):
        if core not in _COMPILED:  # compiled once per model, on its first frame
            _COMPILED[core] = torch.compile(core.encoder_q.forward_embedded)
        blocks = _COMPILED[core]
    return predict_probabilities(
        core,
        x,
        meta["patch"],
        meta["window"],
        stride=cfg.patch.dense_stride if stride is None else stride,
        chunk=cfg.learning.predict_chunk,
        class_from=(
            meta["class_from"]
            if cfg.learning.predict_class_from == "auto"
            else cfg.learning.predict_class_from
        ),
        tau=meta["tau"],
        blocks=blocks,
    )


def levels_of(meta: dict[str, Any], cfg: Any) -> list[int]:
    """The model's class -> level table, unless the configuration gives one."""
    if cfg.levels.mapping is not None:
        return [int(v) for v in explicit_levels(cfg.levels.mapping, len(meta["levels"]))]
    return list(meta["levels"])


def policy_of(meta: dict[str, Any], cfg: Any) -> LevelPolicy:
    """The model's level policy (``levels/fit.py``); a model saved without one gets the
    configuration's platform lines, the drive's quantiles it saved and its drive limit."""
    saved = meta.get("level_policy")
    if saved is not None:
        return LevelPolicy.from_dict(saved)
    stats = meta.get("class_statistics") or {}
    nan, v = float("nan"), cfg.vehicle
    lines = Lines.of(
        v.max_step,
        v.max_slope,
        v.max_brush_height,
        cfg.levels.rigid_penetration,
        stats.get("driven_height", nan),
        stats.get("driven_slope", nan),
    )
    limit = meta.get("drive_limit")
    return LevelPolicy(
        lines, list(meta["levels"]), None if limit is None else DriveLimit.from_dict(limit)
    )


def frame_levels(
    cls: np.ndarray, levels: list[int], features: np.ndarray, meta: dict[str, Any], cfg: Any
) -> np.ndarray:
    """``(n, n)`` uint8 levels of one F_t's classes: the class table ``levels``, then the
    configuration's per-cell stages (``levels.stages``, ``levels/policy.py``)."""
    policy = policy_of(meta, cfg).with_levels(levels)
    return policy.cell_levels(
        cls, features, meta["channels"], cfg.levels.stages, cfg.levels.beyond_drive_factor
    )


def prediction_arrays(
    cls: np.ndarray,
    conf: np.ndarray,
    levels: list[int],
    grid: Any,
    frame: int,
    level: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The arrays of a prediction file (``class``, ``level``, ``confidence``, the grid);
    ``level`` default: the class table of ``cls``."""
    return {
        "class": cls,
        "level": table_lut(levels)[np.asarray(cls, np.intp)] if level is None else level,
        "confidence": conf,
        "x0": np.float64(grid.x0),
        "y0": np.float64(grid.y0),
        "cell_size": np.float64(grid.cell_size),
        "n": np.int64(grid.n),
        "frame": np.int64(frame),
        "levels": np.asarray(levels, np.uint8),
    }

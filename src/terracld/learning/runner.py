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
from terracld.data.ontology import Level
from terracld.errors import InputError, TerraError
from terracld.learning import distributed as dist
from terracld.learning.build import learner_args, make_learner, make_store
from terracld.learning.checkpoint import save_model
from terracld.learning.inputs import FrameInputs, spread_key_frames
from terracld.learning.levels import (
    DriveLimit,
    cell_levels,
    class_statistics,
    drive_limit,
    drive_limit_problem,
    driven_quantile,
    explicit_levels,
    flat_height_of,
    ground_line,
    levels_from_config,
)
from terracld.learning.predict import classes_and_confidence, predict_probabilities
from terracld.learning.trainer import Progress, Trainer, settings_from_config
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
    levels, stats, picked = fit_levels(core, meta, inputs, cfg)
    meta.update(levels=[int(v) for v in levels], class_statistics=stats)
    limit, problem = fit_drive_limit(inputs, cfg, *picked, levels)
    meta["drive_limit"] = None if limit is None else limit.as_dict()
    fitted = drive_limit(
        inputs.features, inputs.positives, inputs.channels, cfg.levels.beyond_drive_quantile
    )
    meta["drive_limit_fitted"] = None if fitted is None else fitted.as_dict()
    if problem is not None:
        meta["drive_limit_off"] = problem
        if dist.rank() == 0:
            logger.warning("%s: %s", out_dir, problem)
    line = risky_cells_line(meta["levels"], meta, cfg)
    if line is not None and dist.rank() == 0:
        logger.info(
            "brush cells of traversable classes taller than %.2f m are risky per cell "
            "(levels.risky_cells=%s)",
            line,
            cfg.levels.risky_cells,
        )
    if dist.rank() == 0:
        save_key_cells(out_dir, inputs, cfg, *picked)
        save_model(out_dir / "model.pt", core, meta)
    return core, meta


def save_key_cells(
    out_dir: Path,
    inputs: FrameInputs,
    cfg: Any,
    features: list[np.ndarray],  # the statistics' key frames
    classes: list[np.ndarray],  # their classes
) -> None:
    """``OUT/key_cells.npz``: the observed cells of the statistics' key frames with their
    classes; ``OUT/driven_cells.npz``: the observed driven cells of every key frame. Both carry
    the travel cost over the drive's own threshold (``levels/evidence.py``)."""
    from terracld.levels.evidence import CellTable, frame_cells

    limit = drive_limit(
        inputs.features, inputs.positives, inputs.channels, cfg.levels.beyond_drive_quantile
    )
    picks = spread_key_frames(range(len(inputs.frames)), cfg.levels.stats_frames)
    key = [
        frame_cells(f, inputs.channels, c, f[-1] > 0, limit, inputs.positives[i])
        for f, c, i in zip(features, classes, picks, strict=True)
    ]
    none = np.full(inputs.features[0].shape[1:], 255, np.uint8)
    driven = [
        frame_cells(f, inputs.channels, none, np.asarray(p, bool) & (f[-1] > 0), limit, p)
        for f, p in zip(inputs.features, inputs.positives, strict=True)
    ]
    CellTable.concat(key).save(out_dir / "key_cells.npz")
    CellTable.concat(driven).save(out_dir / "driven_cells.npz")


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


def fit_drive_limit(
    inputs: FrameInputs,
    cfg: Any,
    features: list[np.ndarray],  # some key frames (fit_levels' picks)
    classes: list[np.ndarray],  # their classes
    levels: list[int],  # the class table
) -> tuple[DriveLimit | None, str | None]:
    """The per-cell limit of the key frames' driven cells, or None with the reason it stays
    off (``levels.beyond_drive_max_share``, ``levels.drive_limit_problem``)."""
    lv = cfg.levels
    q = lv.beyond_drive_quantile
    limit = drive_limit(inputs.features, inputs.positives, inputs.channels, q)
    if limit is None or lv.beyond_drive_factor is None or lv.beyond_drive_max_share is None:
        return limit, None
    factor, share = lv.beyond_drive_factor, lv.beyond_drive_max_share
    problem = drive_limit_problem(limit, features, classes, levels, inputs.channels, factor, share)
    return (None, problem) if problem is not None else (limit, None)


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


def fit_levels(
    core: torch.nn.Module, meta: dict[str, Any], inputs: FrameInputs, cfg: Any
) -> tuple[list[int], dict[str, Any], tuple[list[np.ndarray], list[np.ndarray]]]:
    """The K -> level table: the user's, or the rule on the classes of some key frames; its
    class statistics; and those key frames with their classes."""
    k = cfg.learning.k
    picks = spread_key_frames(range(len(inputs.frames)), cfg.levels.stats_frames)
    feats = [inputs.features[i] for i in picks]
    classes = [predict_frame(core, meta, f, cfg)[0] for f in feats]
    stats = class_statistics(feats, classes, inputs.channels, k)
    driven = {"driven_slope": float("nan"), "driven_height": float("nan")}
    for key, channel, q in (
        ("driven_slope", "normal_angle", cfg.levels.driven_slope_quantile),
        ("driven_height", "dz", cfg.levels.driven_height_quantile),
    ):
        if q is not None:  # over every key frame's driven cells, not only the picks above
            driven[key] = driven_quantile(
                inputs.features, inputs.positives, inputs.channels, channel, q
            )
    if cfg.levels.mapping is not None:
        levels = explicit_levels(cfg.levels.mapping, k)
    else:
        levels = levels_from_config(
            stats, cfg.vehicle, cfg.levels, driven["driven_slope"], driven["driven_height"]
        )
    return [int(x) for x in levels], {**stats.as_dict(), **driven}, (feats, classes)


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


def drive_limit_of(meta: dict[str, Any], cfg: Any) -> tuple[DriveLimit | None, float | None]:
    """The model's per-cell limit (learning/levels.py, cells beyond the drive) and the factor
    the configuration applies it with; ``(None, None)`` when off or for a model without one."""
    factor, saved = cfg.levels.beyond_drive_factor, meta.get("drive_limit")
    if factor is None or saved is None:
        return None, None
    return DriveLimit.from_dict(saved), float(factor)


def frame_levels(
    cls: np.ndarray, levels: list[int], features: np.ndarray, meta: dict[str, Any], cfg: Any
) -> np.ndarray:
    """``(n, n)`` uint8 levels of one F_t's classes: the class table, then the per-cell limit
    and the risky cells (``levels.risky_cells``)."""
    limit, factor = drive_limit_of(meta, cfg)
    top = cfg.levels.max_compliant_height
    brush = None if top is None else (cfg.levels.rigid_penetration, top)
    risky_above = risky_cells_line(levels, meta, cfg)
    return cell_levels(cls, levels, features, meta["channels"], limit, factor, brush, risky_above)


def risky_cells_line(levels: list[int], meta: dict[str, Any], cfg: Any) -> float | None:
    """m, the ground line above which brush cells of traversable level are risky, or None when
    ``levels.risky_cells`` leaves them be (``without_risky_class``: a class is risky already)."""
    mode = cfg.levels.risky_cells
    if mode == "never" or (mode == "without_risky_class" and Level.RISKY in levels):
        return None
    stats = meta.get("class_statistics") or {}
    nan = float("nan")
    heights = stats.get("height") or [nan]
    driven = nan if cfg.levels.driven_height_quantile is None else stats.get("driven_height", nan)
    line = ground_line(heights[0], flat_height_of(cfg.vehicle, cfg.levels), driven)
    return None if np.isnan(line) else line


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
        "level": cell_levels(cls, levels) if level is None else level,
        "confidence": conf,
        "x0": np.float64(grid.x0),
        "y0": np.float64(grid.y0),
        "cell_size": np.float64(grid.cell_size),
        "n": np.int64(grid.n),
        "frame": np.int64(frame),
        "levels": np.asarray(levels, np.uint8),
    }

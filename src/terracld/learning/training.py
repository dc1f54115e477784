"""Training and prediction runs: config + inputs in, files in a folder out (kiss-icp's pipeline).

``run_training`` writes ``OUT/config.yaml``, ``OUT/log.csv``, ``OUT/checkpoint.pt`` (each
epoch, atomically) and ``OUT/model.pt`` (the learner, its level policy and the class
statistics behind it).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from terracld.config import config_to_yaml, write_resolved_config
from terracld.data.ontology import NO_CLASS
from terracld.errors import InputError, TerraError
from terracld.learning import distributed as dist
from terracld.learning.build import learner_args, make_learner, make_store
from terracld.learning.contrastive import TAU
from terracld.learning.inputs import FrameInputs, spread_key_frames
from terracld.learning.model_file import ModelRecord, save_model
from terracld.learning.predictor import predict_frame
from terracld.learning.trainer import Progress, Trainer, TrainingHooks
from terracld.levels.drive import DriveLimit, drive_limit
from terracld.levels.evidence import STATS_FRAMES, CellTable, frame_cells
from terracld.levels.file import explicit_levels
from terracld.levels.fit import fit_policy
from terracld.mapping.features import observed_mask

if TYPE_CHECKING:
    from terracld.config import TerraConfig

logger = logging.getLogger("terracld.learning")


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def run_training(
    cfg: TerraConfig,
    inputs: FrameInputs,
    out_dir: Path,
    device: torch.device,
    resume: bool = False,
    progress: Progress | None = None,
    allow_few_positives: bool = False,
) -> tuple[torch.nn.Module, ModelRecord]:
    """Train on the key frames of ``inputs``; the learner and the record saved with it."""
    from terracld.labels.dataset import make_window_dataset

    check_positives(cfg, inputs, out_dir, allow_few_positives)
    if resume and not (out_dir / "checkpoint.pt").exists():
        raise InputError(
            out_dir / "checkpoint.pt", "not found: nothing to resume (train without --resume)"
        )
    saved = out_dir / "config.yaml"
    if resume and saved.exists() and saved.read_text() != config_to_yaml(cfg):
        raise TerraError(f"{saved}: --resume with another configuration than the run's")
    dataset = make_window_dataset(inputs.features, inputs.positives, inputs.channels, cfg)
    torch.manual_seed(cfg.learning.seed)
    args = learner_args(cfg, inputs.features[0].shape[0], inputs.channels)
    core = make_learner(**args)
    fit_token_scale(core, inputs.features, cfg.patch.m)
    store = make_store(np.stack(inputs.positives), cfg.learning.k)
    hooks = TrainingHooks(progress=progress)
    trainer = Trainer(core, store, dataset, cfg.learning, cfg.patch.m, device, out_dir, hooks)
    if resume:  # read before anything is written: a failed resume leaves the run as it was
        trainer.resume(out_dir / "checkpoint.pt")
    if dist.rank() == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_resolved_config(cfg, out_dir)
    log = trainer.run()
    record, key, driven = finish_model(core, inputs, cfg, args, log)
    if record.level_policy.off is not None and dist.rank() == 0:
        logger.warning("%s: %s", out_dir, record.level_policy.off)
    if dist.rank() == 0:
        key.save(out_dir / "key_cells.npz")
        driven.save(out_dir / "driven_cells.npz")
        save_model(out_dir / "model.pt", core, record)
    return core, record


def finish_model(
    core: torch.nn.Module,
    inputs: FrameInputs,
    cfg: TerraConfig,
    args: dict[str, Any],
    log: list[dict[str, float]],
) -> tuple[ModelRecord, CellTable, CellTable]:
    """The prototypes of ``core`` refitted to its encoder on the key frames of ``inputs``, and
    the record saved with it (level policy fitted on the key frames' classes and the drive),
    with the key frames' and the driven cells behind the policy."""
    refit(core, inputs, cfg)
    record = ModelRecord(
        learner_args=args,
        channels=tuple(inputs.channels),
        patch=cfg.patch.m,
        window=cfg.patch.w,
        tau=TAU,
        class_from="prototypes",  # the refitted prototypes classify
        key_frames=tuple(inputs.frames),
        log=tuple(log),
        levels=(),  # fitted below, from the classes of the key frames
    )
    key, driven, limit = key_cells(core, record, inputs, cfg)
    k = cfg.learning.k
    mapping = None if cfg.levels.mapping is None else explicit_levels(cfg.levels.mapping, k)
    fit = fit_policy(key, driven, k, cfg.vehicle, cfg.levels, limit, mapping)
    for problem in fit.problems if dist.rank() == 0 else ():
        logger.warning("%s", problem)
    record = replace(
        record,
        levels=tuple(fit.policy.levels),
        class_statistics=fit.statistics(),
        level_policy=fit.policy,
        drive_limit=limit,
    )
    return record, key, driven


def key_cells(
    core: torch.nn.Module, record: ModelRecord, inputs: FrameInputs, cfg: TerraConfig
) -> tuple[CellTable, CellTable, DriveLimit | None]:
    """The observed cells of ``STATS_FRAMES`` key frames (spread) with their predicted
    classes, the observed driven cells of every key frame, and the drive limit; the cells carry
    their cost over the drive's threshold (``levels/evidence.py``)."""
    limit = drive_limit(inputs.features, inputs.positives, inputs.channels)
    picks = spread_key_frames(range(len(inputs.frames)), STATS_FRAMES)
    key = []
    for i in picks:
        f = inputs.features[i]
        cls = predict_frame(core, record, f, cfg)[0]
        key.append(
            frame_cells(f, inputs.channels, cls, observed_mask(f), limit, inputs.positives[i])
        )
    none = np.full(inputs.features[0].shape[1:], NO_CLASS, np.uint8)
    driven = [
        frame_cells(f, inputs.channels, none, np.asarray(p, bool) & (observed_mask(f)), limit, p)
        for f, p in zip(inputs.features, inputs.positives, strict=True)
    ]
    return CellTable.concat(key), CellTable.concat(driven), limit


def refit(core: torch.nn.Module, inputs: FrameInputs, cfg: TerraConfig) -> None:
    """The prototypes refitted to the trained encoder over ``REFIT_FRAMES`` key frames
    (learning/refit.py); every rank the same."""
    from terracld.learning.refit import REFIT_FRAMES, consensus_refit, key_frame_tokens

    lc = cfg.learning
    picks = spread_key_frames(range(len(inputs.frames)), REFIT_FRAMES)
    z, positive = key_frame_tokens(
        core,
        [inputs.features[i] for i in picks],
        [inputs.positives[i] for i in picks],
        cfg.patch.m,
        cfg.patch.w,
        cfg.patch.dense_stride,
    )
    if len(z) < lc.k:
        logger.warning("prototypes kept as trained: %d key-frame tokens, K = %d", len(z), lc.k)
        return
    generator = torch.Generator().manual_seed(lc.seed)
    psi = consensus_refit(z, positive, lc.k, generator)
    core.prototypes.copy_(psi.to(core.prototypes))
    logger.info("prototypes refitted to the trained encoder over %d tokens", len(z))


def check_positives(
    cfg: TerraConfig, inputs: FrameInputs, out_dir: Path, allow_few: bool = False
) -> None:
    """Refuse (or with ``allow_few``, warn) when the key frames hold too few valid positive
    tokens to learn class 0 from (learning/preflight.py)."""
    from terracld.learning.preflight import count_positives, positives_problem

    count = count_positives(inputs.features, inputs.positives)
    problem = positives_problem(count, cfg.learning.min_positives)
    if problem is None:
        return
    source = inputs.source or out_dir
    if allow_few:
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

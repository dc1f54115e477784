"""Distillation of the LW-Transformer's dense predictions into a per-cell student.

The student (:class:`~terracld.model.student.CellStudent`) gives every cell its own prediction
in one convolutional pass. It is trained on the teacher's full-resolution outputs (dense stride
1) on F_t of frames of the training drive, so no label is involved:

    L = Σ_cells  known · ( −Σ_k p_k^teacher · log softmax(student(F_t))_k ) / Σ_cells known

(the soft cross-entropy, i.e. the KL divergence to the teacher up to a constant), over the
cells the stream classifies (``known``: cells with an elevation). After every epoch the student
is compared with the teacher on frames of a *validation* drive (share of known cells whose
level, and class, agree), and the epoch that agrees best is kept.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from terracld.model.student import CellStudent


@dataclass
class DistillSet:
    """Maps and the teacher's answers on them, stacked."""

    features: torch.Tensor  # (N, C, n, n) float32 F_t
    target: torch.Tensor  # (N, K, n, n) float16 teacher probabilities
    known: torch.Tensor  # (N, n, n) bool, cells classified

    def __len__(self) -> int:
        return self.features.shape[0]

    def teacher_classes(self) -> torch.Tensor:
        return self.target.argmax(dim=1)  # (N, n, n)


@dataclass
class DistillSettings:
    epochs: int = 30
    batch: int = 4  # maps a step
    lr: float = 3e-3  # Adam, cosine decay to 0 over the epochs
    weight_decay: float = 1e-4
    seed: int = 0
    dtype: torch.dtype = torch.float32  # of the convolutions (bfloat16: autocast, as streamed)


def channel_scale(features: Sequence[np.ndarray], known: Sequence[np.ndarray]) -> np.ndarray:
    """``(C,)`` 1 / RMS of every channel over the known cells (1 for an all-zero channel)."""
    sq = np.zeros(features[0].shape[0])
    count = 0
    for x, k in zip(features, known, strict=True):
        sq += np.square(x[:, k].astype(np.float64)).sum(axis=1)  # (C,)
        count += int(k.sum())
    rms = np.sqrt(sq / max(count, 1))
    return np.where(rms > 0, 1.0 / np.where(rms > 0, rms, 1.0), 1.0)


def soft_cross_entropy(
    logits: torch.Tensor, target: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    """Mean over weighted cells of −Σ_k target_k log softmax(logits)_k, with
    ``logits, target: (B, K, H, W)`` and ``weight: (B, H, W)``."""
    ce = -(target * F.log_softmax(logits, dim=1)).sum(dim=1)  # (B, H, W)
    return (ce * weight).sum() / weight.sum().clamp(min=1.0)


def majority_share(target: torch.Tensor, known: torch.Tensor) -> float:
    """Share of the known cells of the teacher's most common class: the class agreement of a
    student that answers that one class everywhere."""
    cls = target.argmax(dim=1)[known]
    if cls.numel() == 0:
        return 0.0
    return float(torch.bincount(cls.long()).max()) / cls.numel()


def agreement(
    student_cls: torch.Tensor, teacher_cls: torch.Tensor, known: torch.Tensor, levels: list[int]
) -> tuple[float, float]:
    """Shares of the known cells whose class, and level, the two give alike."""
    lut = torch.as_tensor(levels, dtype=torch.long)
    same_cls = (student_cls == teacher_cls)[known]
    same_lvl = (lut[student_cls] == lut[teacher_cls])[known]
    n = max(int(known.sum()), 1)
    return int(same_cls.sum()) / n, int(same_lvl.sum()) / n


def _autocast(dtype: torch.dtype) -> torch.autocast:
    return torch.autocast("cpu", torch.bfloat16, enabled=dtype == torch.bfloat16)


@torch.no_grad()
def student_classes(
    student: CellStudent,
    features: torch.Tensor,
    chunk: int = 8,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """``(N, n, n)`` argmax class of every cell of ``features: (N, C, n, n)``."""
    student.eval()
    with _autocast(dtype):
        return torch.cat([student(x).argmax(dim=1) for x in features.split(chunk)])


def train_student(
    student: CellStudent,
    train: DistillSet,
    val: DistillSet,
    settings: DistillSettings,
    levels: list[int],
    on_epoch: Callable[[dict], None] | None = None,
    deadline: float | None = None,  # time.perf_counter() s: no epoch starts that would end later
) -> tuple[dict[str, torch.Tensor], list[dict]]:
    """Fit ``student`` to the teacher on ``train``; returns the state that agrees best on ``val``
    and one row per epoch (loss, validation class and level agreement). With ``deadline``, the
    epochs stop where the next, at the last one's pace, would end after it (one at least)."""
    gen = torch.Generator().manual_seed(settings.seed)
    opt = torch.optim.Adam(student.parameters(), settings.lr, weight_decay=settings.weight_decay)
    steps = settings.epochs * -(-len(train) // settings.batch)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(steps, 1))
    val_teacher = val.teacher_classes()
    best: tuple[float, float] = (-1.0, -1.0)
    best_state = copy.deepcopy(student.state_dict())
    rows = []
    epoch_s = 0.0
    for epoch in range(settings.epochs):
        tic = time.perf_counter()
        if epoch and deadline is not None and tic + epoch_s > deadline:
            break
        student.train()
        order = torch.randperm(len(train), generator=gen)
        total, n_batches = 0.0, 0
        for idx in order.split(settings.batch):
            with _autocast(settings.dtype):
                logits = student(train.features[idx])  # (B, K, n, n)
            target, weight = train.target[idx].float(), train.known[idx].float()
            loss = soft_cross_entropy(logits.float(), target, weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach())
            n_batches += 1
        cls_agree, lvl_agree = agreement(
            student_classes(student, val.features, dtype=settings.dtype),
            val_teacher,
            val.known,
            levels,
        )
        row = {
            "epoch": epoch,
            "loss": total / max(n_batches, 1),
            "val_class_agreement": cls_agree,
            "val_level_agreement": lvl_agree,
        }
        rows.append(row)
        if (lvl_agree, cls_agree) > best:
            best = (lvl_agree, cls_agree)
            best_state = copy.deepcopy(student.state_dict())
        if on_epoch is not None:
            on_epoch(row)
        epoch_s = time.perf_counter() - tic
    return best_state, rows

"""Config -> learner and pseudo-label store (the one place that reads those sections)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from terracld.learning.pico import LabelDisambiguation
from terracld.learning.pseudo_labels import PseudoLabelStore
from terracld.model.factory import encoder_kwargs, make_encoder


def make_learner(
    encoder_args: dict[str, Any], k: int, queue: int, classifier_hidden: int
) -> LabelDisambiguation:
    """The learner around ``make_encoder(**encoder_args)``."""
    encoder = make_encoder(**encoder_args)
    return LabelDisambiguation(encoder, encoder.out_dim, k, queue, classifier_hidden)


def learner_args(cfg: Any, in_channels: int) -> dict[str, Any]:
    """``make_learner`` keyword arguments from a ``TerraConfig`` (saved with the model)."""
    return {
        "encoder_args": encoder_kwargs(cfg.model, cfg.patch, in_channels),
        "k": cfg.learning.k,
        "queue": cfg.learning.queue,
        "classifier_hidden": cfg.model.classifier_hidden,
    }


def candidate_maps(positives: np.ndarray | torch.Tensor, k: int) -> torch.Tensor:
    """Eq. (2) per cell: ``positives: (F, n, n)`` bool -> ``(F, n, n, K)`` 0/1 float32."""
    pos = torch.as_tensor(np.asarray(positives, dtype=bool))
    cand = torch.ones(*pos.shape, k)  # (F, n, n, K)
    cand[pos, 1:] = 0.0
    return cand


def make_store(positives: np.ndarray | torch.Tensor, k: int, pool: int = 1) -> PseudoLabelStore:
    return PseudoLabelStore(candidate_maps(positives, k), pool)

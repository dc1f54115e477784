"""L_cls: cross-entropy of the classifier f_c against the soft pseudo labels y_n (eq. 9)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def classification_loss(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """``mean_i Σ_j −y_n[i, j] · log softmax(logits)[i, j]`` of logits ``(N, K)`` and soft
    pseudo labels ``targets: (N, K)`` (rows sum to 1, no gradient)."""
    log_p = F.log_softmax(logits, dim=1)  # (N, K)
    return -(targets.detach() * log_p).sum(dim=1).mean()

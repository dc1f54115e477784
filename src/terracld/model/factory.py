"""Config -> encoder: the one place that reads ``ModelConfig``; components get plain kwargs."""

from __future__ import annotations

from typing import Any

from torch import nn

from terracld.model.cnn import AlexNetEncoder, ResNet18Encoder
from terracld.model.transformer import LWTransformer, LWTransformerConfig

ENCODERS = ("lw_transformer", "resnet18", "alexnet")


def make_encoder(
    kind: str,
    in_channels: int,
    patch: int,
    window: int,
    dim: int = 32,
    depth: int = 8,
    heads: int = 4,
    mlp_ratio: float = 4.0,  # hidden size of the block MLP, as a multiple of D
    dropout: float = 0.0,
    cnn_width: int = 64,  # channel scale of the ablation's CNN encoders (64: the originals)
) -> nn.Module:
    """An encoder mapping tokens ``(B, W*W, C*M*M)`` to unit embeddings ``(B, W*W, D)``, with
    an ``out_dim`` attribute (D)."""
    if kind == "lw_transformer":
        cfg = LWTransformerConfig(
            in_dim=in_channels * patch * patch,
            window=window,
            dim=dim,
            depth=depth,
            heads=heads,
            mlp_ratio=mlp_ratio,
            dropout=dropout,
        )
        return LWTransformer(cfg)
    if kind == "resnet18":
        return ResNet18Encoder(in_channels, patch, dim, width=cnn_width)
    if kind == "alexnet":
        return AlexNetEncoder(in_channels, patch, dim, width=cnn_width)
    raise ValueError(f"unknown encoder {kind!r}; known: {', '.join(ENCODERS)}")


def encoder_kwargs(model_cfg: Any, patch_cfg: Any, in_channels: int) -> dict[str, Any]:
    """``make_encoder`` keyword arguments from the ``model`` and ``patch`` config sections."""
    return {
        "kind": model_cfg.encoder,
        "in_channels": in_channels,
        "patch": patch_cfg.m,
        "window": patch_cfg.w,
        "dim": model_cfg.dim,
        "depth": model_cfg.depth,
        "heads": model_cfg.heads,
    }

"""Config -> encoder: the one place that reads ``ModelConfig``; components get plain values."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from torch import nn

from terracld.model.cnn import AlexNetEncoder, ResNet18Encoder
from terracld.model.transformer import LWTransformer, LWTransformerConfig

if TYPE_CHECKING:
    from terracld.config import ModelConfig, PatchConfig

ENCODERS = ("lw_transformer", "resnet18", "alexnet")


@dataclass(frozen=True)
class EncoderSpec:
    """What :func:`make_encoder` builds: the encoder's kind, its tokens' layout, its size."""

    kind: str  # one of ENCODERS
    in_channels: int  # C, channels of the feature map
    patch: int  # M, cells along a patch side
    window: int  # W, patches along a window side
    dim: int = 32  # D, embedding size
    depth: int = 8  # transformer blocks
    heads: int = 4  # attention heads a block
    mlp_ratio: float = 4.0  # hidden size of the block MLP, as a multiple of D
    dropout: float = 0.0  # probability, in the transformer's blocks
    cnn_width: int = 64  # channel scale of the ablation's CNN encoders (64: the originals)


def make_encoder(spec: EncoderSpec) -> nn.Module:
    """An encoder mapping tokens ``(B, W*W, C*M*M)`` to unit embeddings ``(B, W*W, D)``, with
    an ``out_dim`` attribute (D)."""
    kind, in_channels, patch, dim = spec.kind, spec.in_channels, spec.patch, spec.dim
    if kind == "lw_transformer":
        cfg = LWTransformerConfig(
            in_dim=in_channels * patch * patch,
            window=spec.window,
            dim=dim,
            depth=spec.depth,
            heads=spec.heads,
            mlp_ratio=spec.mlp_ratio,
            dropout=spec.dropout,
        )
        return LWTransformer(cfg)
    if kind == "resnet18":
        return ResNet18Encoder(in_channels, patch, dim, width=spec.cnn_width)
    if kind == "alexnet":
        return AlexNetEncoder(in_channels, patch, dim, width=spec.cnn_width)
    raise ValueError(f"unknown encoder {kind!r}; known: {', '.join(ENCODERS)}")


def encoder_kwargs(
    model_cfg: ModelConfig, patch_cfg: PatchConfig, in_channels: int
) -> dict[str, Any]:
    """The fields of :class:`EncoderSpec` by name (the form saved with a model) from the
    ``model`` and ``patch`` config sections."""
    return {
        "kind": model_cfg.encoder,
        "in_channels": in_channels,
        "patch": patch_cfg.m,
        "window": patch_cfg.w,
        "dim": model_cfg.dim,
        "depth": model_cfg.depth,
        "heads": model_cfg.heads,
    }

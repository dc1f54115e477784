"""The local window based transformer encoder f (paper III-C, eq. 3).

A window's W×W flattened patches are embedded linearly to D, passed through ``depth`` pre-LN
blocks (self-attention over the window's W×W tokens, then a 2-layer MLP, each with a residual),
and the last block's output is L2-normalised per token:

    Z⁰ = E,   Ẑˡ = LW-MSA(LN(Zˡ⁻¹)) + Zˡ⁻¹,   Zˡ = MLP(LN(Ẑˡ)) + Ẑˡ,   z = Zᴸ / ‖Zᴸ‖₂.

Attention runs over one window only.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class LWTransformerConfig:
    in_dim: int  # C*M*M, a flattened patch
    window: int = 10  # W, patches along a window side
    dim: int = 32  # D
    depth: int = 8
    heads: int = 4
    mlp_ratio: float = 4.0
    dropout: float = 0.0


class WindowAttention(nn.Module):
    """Multi-head self-attention over the tokens of one window (LW-MSA)."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.dropout = dropout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, t, d = x.shape  # (B, T, D), T = W*W
        qkv = self.qkv(x).view(b, t, 3, self.heads, d // self.heads)  # (B, T, 3, h, hs)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)  # 3 x (B, h, T, hs)
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=p)  # (B, h, T, hs)
        y = y.transpose(1, 2).reshape(b, t, d)  # (B, T, D)
        return self.proj(y)


class Block(nn.Module):
    """Pre-LN transformer block: x + LW-MSA(LN(x)), then x + MLP(LN(x))."""

    def __init__(self, cfg: LWTransformerConfig) -> None:
        super().__init__()
        hidden = round(cfg.dim * cfg.mlp_ratio)
        self.norm1 = nn.LayerNorm(cfg.dim)
        self.attn = WindowAttention(cfg.dim, cfg.heads, cfg.dropout)
        self.norm2 = nn.LayerNorm(cfg.dim)
        self.mlp = nn.Sequential(
            nn.Linear(cfg.dim, hidden),
            nn.GELU(),
            nn.Dropout(cfg.dropout),
            nn.Linear(hidden, cfg.dim),
            nn.Dropout(cfg.dropout),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))  # (B, T, D)
        return x + self.mlp(self.norm2(x))  # (B, T, D)


class LWTransformer(nn.Module):
    """Tokens ``(B, W*W, C*M*M)`` -> unit embeddings ``(B, W*W, D)``."""

    def __init__(self, cfg: LWTransformerConfig) -> None:
        super().__init__()
        if cfg.dim % cfg.heads:
            raise ValueError(f"dim {cfg.dim} must be a multiple of heads {cfg.heads}")
        self.cfg = cfg
        self.out_dim = cfg.dim
        self.embed = nn.Linear(cfg.in_dim, cfg.dim)  # the linear embedding E
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.depth))
        self.apply(_init_weights)

    def forward_embedded(self, e: torch.Tensor) -> torch.Tensor:
        """Blocks and normalisation from the embedding ``E: (B, W*W, D)``."""
        for block in self.blocks:
            e = block(e)  # (B, W*W, D)
        return F.normalize(e, dim=-1)  # (B, W*W, D), unit rows

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.forward_embedded(self.embed(tokens))  # (B, W*W, D)


def _init_weights(module: nn.Module) -> None:
    if isinstance(module, nn.Linear):
        nn.init.trunc_normal_(module.weight, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)

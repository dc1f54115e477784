"""What the encoder sees of a patch: heights relative to the patch's ground, unit-scale channels.

F_t carries heights relative to the vehicle's ground point (docs/design.md §1); each token's
height channels are taken relative to its own centre cell instead (docs/design.md §11):

    r_p      = μ(c_p)      if the centre cell c_p has a predicted elevation (Σ > 0),
               μ̂(c_p)     elif it is observed, else 0;
    x'_h(q)  = x_h(q) − r_p · v_h(q)     for each height channel h and cell q of patch p,

with v_h(q) = 1 where channel h holds a value at q (observed for μ̂, z_min, z_max; predicted for μ)
and 0 on fill. Then every channel is divided by its scale s_c (``scale``, fitted on the training key
frames: the standard deviation over observed cells of the relative tokens): x''_c = x'_c / s_c.

The embedding of every token of a map is then one convolution plus a per-token correction
(``learning/predict.py``): E(p) = conv(x / s, W)(p) + b − r_p · conv(v / s, W_h)(p).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

OBSERVED_HEIGHTS = ("mu_obs", "z_min", "z_max")  # m, defined where the cell is observed
PREDICTED_HEIGHT = "mu"  # m, defined where Σ > 0 (BGK's prediction)


class TokenInput(nn.Module):
    """Tokens ``(B, T, C*M*M)`` -> tokens of the same shape, relative heights, unit scale."""

    scale: torch.Tensor
    height: torch.Tensor

    def __init__(self, channels: Sequence[str], m: int) -> None:
        super().__init__()
        names = list(channels)
        self.m, self.c = m, len(names)
        self.observed = names.index("observed") if "observed" in names else len(names) - 1
        self.mu = names.index(PREDICTED_HEIGHT) if PREDICTED_HEIGHT in names else -1
        self.var = names.index("var") if "var" in names else -1
        self.mu_obs = names.index("mu_obs") if "mu_obs" in names else -1
        is_height = [n in OBSERVED_HEIGHTS or n == PREDICTED_HEIGHT for n in names]
        self.register_buffer("height", torch.tensor(is_height, dtype=torch.bool))
        self.register_buffer("scale", torch.ones(len(names)))

    def validity(self, x: torch.Tensor) -> torch.Tensor:
        """``v_h`` of the module docstring: ``x: (..., C, a, b) -> (..., H, a, b)`` float."""
        observed = (x[..., self.observed, :, :] > 0).to(x.dtype)  # (..., a, b)
        rows = []
        for c in torch.nonzero(self.height).flatten().tolist():
            if c == self.mu and self.var >= 0:
                rows.append((x[..., self.var, :, :] > 0).to(x.dtype))
            else:
                rows.append(observed)
        return torch.stack(rows, dim=-3)  # (..., H, a, b)

    def reference(self, centre: torch.Tensor) -> torch.Tensor:
        """r of the module docstring from centre-cell values ``(..., C) -> (...,)``."""
        r = torch.zeros_like(centre[..., 0])
        if self.mu_obs >= 0:
            r = torch.where(centre[..., self.observed] > 0, centre[..., self.mu_obs], r)
        if self.mu >= 0 and self.var >= 0:
            r = torch.where(centre[..., self.var] > 0, centre[..., self.mu], r)
        return r

    def relative(self, tokens: torch.Tensor) -> torch.Tensor:
        """Relative heights (no scaling), ``(B, T, C*M*M)``."""
        b, t, _ = tokens.shape
        m, h = self.m, self.m // 2
        p = tokens.reshape(b, t, self.c, m, m)  # (B, T, C, M, M)
        if not bool(self.height.any()):
            return p.reshape(b, t, -1)
        r = self.reference(p[..., h, h])  # (B, T)
        shift = torch.zeros_like(p)
        shift[:, :, self.height] = r[..., None, None, None] * self.validity(p)  # (B, T, H, M, M)
        return (p - shift).reshape(b, t, -1)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        b, t, _ = tokens.shape
        p = self.relative(tokens).reshape(b, t, self.c, self.m, self.m)
        return (p / self.scale[:, None, None]).reshape(b, t, -1)

    @torch.no_grad()
    def fit_scale(self, tokens: torch.Tensor) -> None:
        """``scale`` from sample tokens ``(N, T, C*M*M)``: std over observed cells, per channel
        (1 for the observed mask itself and for channels without spread)."""
        p = self.relative(tokens).reshape(-1, self.c, self.m * self.m)  # (N·T, C, M·M)
        obs = p[:, self.observed] > 0  # (N·T, M·M)
        values = p.permute(1, 0, 2)[:, obs]  # (C, cells)
        std = values.std(dim=1) if values.shape[1] > 1 else torch.ones(self.c)
        std = torch.where(torch.isfinite(std) & (std > 1e-8), std, torch.ones_like(std))
        std[self.observed] = 1.0
        self.scale.copy_(std)

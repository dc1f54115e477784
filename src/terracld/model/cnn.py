"""Per-patch CNN encoders of the ablation (paper IV-D, Table I), adapted to M×M inputs.

Both take the same tokens as the LW-Transformer, ``(B, W*W, C*M*M)``, and return unit
embeddings ``(B, W*W, D)``, but encode each patch on its own. ``width`` scales every layer
(64 gives the original channel counts).

ResNet-18-style: a 3×3 stem without max-pool, four stages of two basic blocks with strides 1, 2, 2,
2 (11 → 11 → 6 → 3 → 2), global average pooling and a linear head to D.

AlexNet-style: five 3×3 convolutions (channels 1, 3, 6, 4, 4 × width) with ReLU and two 2×2
max-pools (11 → 5 → 2), then a 2-layer MLP head to D.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.shortcut = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return F.relu(y + self.shortcut(x))


class _PatchEncoder(nn.Module):
    """Shared token <-> patch plumbing: subclasses map ``(N, C, M, M) -> (N, D)``."""

    def __init__(self, in_channels: int, patch: int, dim: int) -> None:
        super().__init__()
        self.in_channels, self.patch, self.out_dim = in_channels, patch, dim

    def encode_patches(self, x: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        b, t, _ = tokens.shape  # (B, W*W, C*M*M)
        x = tokens.reshape(b * t, self.in_channels, self.patch, self.patch)  # (B*W*W, C, M, M)
        z = self.encode_patches(x)  # (B*W*W, D)
        return F.normalize(z, dim=-1).view(b, t, -1)  # (B, W*W, D)


class ResNet18Encoder(_PatchEncoder):
    def __init__(self, in_channels: int, patch: int, dim: int, width: int = 64) -> None:
        super().__init__(in_channels, patch, dim)
        w = [width, 2 * width, 4 * width, 8 * width]
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, w[0], 3, 1, 1, bias=False), nn.BatchNorm2d(w[0]), nn.ReLU()
        )
        stages, cin = [], w[0]
        for cout, stride in zip(w, (1, 2, 2, 2), strict=True):
            stages += [BasicBlock(cin, cout, stride), BasicBlock(cout, cout, 1)]
            cin = cout
        self.stages = nn.Sequential(*stages)
        self.head = nn.Linear(w[3], dim)

    def encode_patches(self, x: torch.Tensor) -> torch.Tensor:
        y = self.stages(self.stem(x))  # (N, 8w, 2, 2) for M = 11
        return self.head(y.mean(dim=(2, 3)))  # (N, D)


class AlexNetEncoder(_PatchEncoder):
    def __init__(self, in_channels: int, patch: int, dim: int, width: int = 64) -> None:
        super().__init__(in_channels, patch, dim)
        c = [width, 3 * width, 6 * width, 4 * width, 4 * width]
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, c[0], 3, 1, 1),
            nn.ReLU(),
            nn.Conv2d(c[0], c[1], 3, 1, 1),
            nn.ReLU(),
            nn.AdaptiveMaxPool2d(max(patch // 2, 1)),  # 11 -> 5, a 2x2 max-pool
            nn.Conv2d(c[1], c[2], 3, 1, 1),
            nn.ReLU(),
            nn.Conv2d(c[2], c[3], 3, 1, 1),
            nn.ReLU(),
            nn.Conv2d(c[3], c[4], 3, 1, 1),
            nn.ReLU(),
            nn.AdaptiveMaxPool2d(max(patch // 4, 1)),  # 5 -> 2
        )
        side = max(patch // 4, 1)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(c[4] * side * side, 4 * width),
            nn.ReLU(),
            nn.Linear(4 * width, dim),
        )

    def encode_patches(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))  # (N, D)

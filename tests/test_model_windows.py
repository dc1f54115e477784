"""Window partition / reverse and patch tokens."""

from __future__ import annotations

import torch

from terracld.model.windows import patchify, unpatchify, window_partition, window_reverse


def test_partition_reverse_are_inverses() -> None:
    x = torch.randn(2, 3, 12, 18)
    parts = window_partition(x, 6)
    assert parts.shape == (2 * 2 * 3, 3, 6, 6)
    assert torch.equal(window_reverse(parts, 6, 12, 18), x)


def test_partition_order_is_row_major() -> None:
    x = torch.arange(16.0).view(1, 1, 4, 4)
    parts = window_partition(x, 2)  # (4, 1, 2, 2)
    assert parts[1, 0].tolist() == [[2.0, 3.0], [6.0, 7.0]]  # top-right window second
    assert parts[2, 0, 0, 0] == 8.0


def test_patchify_shapes_order_and_inverse() -> None:
    b, c, m, w = 2, 4, 3, 5
    x = torch.randn(b, c, w * m, w * m)
    tokens = patchify(x, m)
    assert tokens.shape == (b, w * w, c * m * m)
    # token p = (row r, col s) holds the patch x[:, :, rM:(r+1)M, sM:(s+1)M], channel-major
    r, s = 1, 3
    expect = x[:, :, r * m : (r + 1) * m, s * m : (s + 1) * m].reshape(b, -1)
    assert torch.equal(tokens[:, r * w + s], expect)
    assert torch.equal(unpatchify(tokens, m, c), x)

"""The terrain models by name: the fused model of the paper and the BEV inputs of its ablation."""

from __future__ import annotations

from typing import Any

from terracld.mapping.bev import MultiScanBev, SingleScanBev
from terracld.mapping.terrain import FusedTerrainModel, TerrainModel


def make_terrain_model(kind: str, **kwargs: Any) -> TerrainModel:
    """The model called ``kind`` (``full``, ``s_bev``, ``m_bev``) built from plain arguments;
    arguments a kind does not use are ignored."""
    common = ("cell_size", "n_cells", "min_range", "max_range", "fill_value")
    full = (*common, "keep_radius", "length_scale", "sigma0", "bilateral_sigma", "min_weight")
    if kind == "full":
        return FusedTerrainModel(**{k: v for k, v in kwargs.items() if k in full})
    if kind == "s_bev":
        return SingleScanBev(**{k: v for k, v in kwargs.items() if k in common})
    if kind == "m_bev":
        return MultiScanBev(**{k: v for k, v in kwargs.items() if k in (*common, "scans")})
    raise ValueError(f"unknown terrain model {kind!r} (full, s_bev, m_bev)")

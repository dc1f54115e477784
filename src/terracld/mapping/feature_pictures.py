"""Pictures of the channels of a feature map, like the paper's Fig. 3 (matplotlib, Agg).

Each panel is seen from above with world x up and world y to the left, the vehicle at the
centre with an arrow along its heading, a scale bar in metres and a colour bar. Observed layers
are blank where nothing was observed, the predicted layers where BGK made no prediction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from terracld.io import atomic_path
from terracld.mapping.terrain import FeatureMap
from terracld.picture import data_direction, draw_scale_bar, draw_vehicle

# name -> (title, unit, colour map)
_STYLE = {
    "mu_obs": ("observed mean μ̂", "m", "terrain"),
    "var_obs": ("observed variance Σ̂", "m²", "magma"),
    "mu": ("predicted mean μ", "m", "terrain"),
    "var": ("predicted variance Σ", "m²", "magma"),
    "dz": ("max − min δz", "m", "viridis"),
    "normal_angle": ("normal angle θn", "deg", "cividis"),
    "concavity": ("concavity θ̄c (+ convex)", "deg", "coolwarm"),
    "observed": ("observed", "", "gray"),
    "z_min": ("min z", "m", "terrain"),
    "z_max": ("max z", "m", "terrain"),
    "log_count": ("ln(1 + points)", "", "viridis"),
}
_OBSERVED_ONLY = {"mu_obs", "var_obs", "dz", "z_min", "z_max"}
_PREDICTED = {"mu", "var", "normal_angle", "concavity"}
_ANGLES = {"normal_angle", "concavity"}


def _limits(name: str, values: np.ndarray) -> tuple[float, float]:
    if values.size == 0:
        return 0.0, 1.0
    if name == "observed":
        return 0.0, 1.0
    if name == "concavity":
        v = float(np.percentile(np.abs(values), 99)) or 1.0
        return -v, v
    lo, hi = np.percentile(values, [1, 99])
    return float(lo), float(max(hi, lo + 1e-6))


def render_feature_map(
    path: str | Path,
    fmap: FeatureMap,
    title: str = "",
    dpi: int = 80,
    heading: float | None = None,  # rad, the vehicle's world yaw; None: position only
) -> Path:
    """Write a PNG of every channel of ``fmap`` to ``path`` (atomically); returns the path."""
    from matplotlib.figure import Figure  # no pyplot: no global state, safe off the main thread

    names = fmap.channels
    observed = fmap.channel("observed") > 0.5 if "observed" in names else None
    predicted = None
    if observed is not None and {"mu", "var"} <= set(names):  # undefined cells: both at fill
        predicted = observed | (fmap.channel("mu") != fmap.channel("var"))
    cols = 4
    rows = -(-len(names) // cols)
    fig = Figure(figsize=(3.2 * cols, 3.0 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    half = fmap.grid.n * fmap.grid.cell_size / 2
    extent = (half, -half, -half, half)  # y from +half (left) to −half; x from −half to +half
    for ax, name, layer in zip(axes.flat, names, fmap.features, strict=False):
        label, unit, cmap = _STYLE.get(name, (name, "", "viridis"))
        data = np.degrees(layer) if name in _ANGLES else layer.astype(np.float64)
        valid = observed if name in _OBSERVED_ONLY else (predicted if name in _PREDICTED else None)
        shown = data if valid is None else np.ma.masked_where(~valid, data)
        vmin, vmax = _limits(name, data if valid is None else data[valid])
        image = shown[::-1, ::-1]  # rows: x from +half down; columns: y from +half (left)
        im = ax.imshow(image, cmap=cmap, vmin=vmin, vmax=vmax, extent=extent, origin="upper")
        direction = None if heading is None else data_direction(heading, "yx")
        draw_vehicle(ax, 0.0, 0.0, direction, size=0.2 * half, label=None)
        draw_scale_bar(ax)
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=7)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02, label=unit).ax.tick_params(labelsize=7)
    for ax in axes.flat[len(names) :]:
        ax.axis("off")
    axes[0, 0].set_ylabel("x (m)", fontsize=8)
    axes[0, 0].set_xlabel("y (m)", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return path

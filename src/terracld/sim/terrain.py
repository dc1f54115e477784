"""The ground of a world: heightfield, ground class raster and grass height, from a seed.

Rasters are ``(n, n)`` with row ``i`` at ``y = y0 + i * cell`` and column ``j`` at
``x = x0 + j * cell`` (cell centres). The heightfield is the visible surface: over water it is
the water level. Relief is spectral noise (Gaussian low-pass of white noise) plus the style's
features: a planar tilt, gullies, ditches, mounds and beds of rubble stones (gobi), a flattened
concrete pad, an asphalt road, a pond and puddles (meadow), bare scree where the hillside is too
steep for grass (hills). Other ground patches (dirt, mud) only change the class.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, special

from terracld.data.ontology import Ontology, get_ontology
from terracld.sim.styles import Style

RELLIS = get_ontology("rellis3d")


def class_id(name: str, ontology: Ontology = RELLIS) -> int:
    return ontology.id_of(name)


@dataclass(frozen=True)
class Grid:
    """A square raster: ``n`` cells of ``cell`` metres, cell (0, 0) centred at (x0, y0)."""

    x0: float
    y0: float
    cell: float
    n: int

    @classmethod
    def centred(cls, size: float, cell: float) -> Grid:
        n = round(size / cell)
        half = n * cell / 2
        return cls(x0=-half + cell / 2, y0=-half + cell / 2, cell=cell, n=n)

    def coords(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates ``x, y``, each ``(n, n)``."""
        axis = np.arange(self.n) * self.cell
        return np.meshgrid(self.x0 + axis, self.y0 + axis)  # (n, n) each, x varies along j

    def index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of the cells holding points ``x, y`` (clipped to the raster)."""
        j = np.clip(np.round((np.asarray(x) - self.x0) / self.cell), 0, self.n - 1).astype(int)
        i = np.clip(np.round((np.asarray(y) - self.y0) / self.cell), 0, self.n - 1).astype(int)
        return i, j

    def sample(self, raster: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of ``raster`` at ``x, y`` (clamped at the border)."""
        u = np.clip((np.asarray(x, dtype=float) - self.x0) / self.cell, 0, self.n - 1.000001)
        v = np.clip((np.asarray(y, dtype=float) - self.y0) / self.cell, 0, self.n - 1.000001)
        j, i = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - j, v - i
        top = raster[i, j] * (1 - fu) + raster[i, j + 1] * fu
        bottom = raster[i + 1, j] * (1 - fu) + raster[i + 1, j + 1] * fu
        return top * (1 - fv) + bottom * fv


@dataclass(frozen=True)
class Ground:
    grid: Grid
    height: np.ndarray  # (n, n) float64, m, the visible surface (water level over water)
    classes: np.ndarray  # (n, n) uint16, RELLIS-3D id of the surface
    grass: np.ndarray  # (n, n) float64, m, grass height above ``height`` (0: none)
    pad_centre: tuple[float, float] | None  # m, centre of the concrete pad, if any


def smooth_noise(rng: np.random.Generator, n: int, cell: float, wavelength: float) -> np.ndarray:
    """Zero-mean, unit-std noise ``(n, n)`` with features about ``wavelength`` metres wide."""
    white = rng.standard_normal((n, n))
    fy = np.fft.fftfreq(n, d=cell)[:, None]
    fx = np.fft.rfftfreq(n, d=cell)[None, :]
    lowpass = np.exp(-2.0 * (np.hypot(fx, fy) * wavelength) ** 2)  # (n, n // 2 + 1)
    field = np.fft.irfft2(np.fft.rfft2(white) * lowpass, s=(n, n))
    std = field.std()
    return field / std if std > 0 else field


def _random_curve(rng: np.random.Generator, half: float, points: int = 12) -> np.ndarray:
    """A smooth curve ``(points * 20, 2)`` crossing the square [-half, half]²."""
    start = rng.uniform(-half, half)
    heading = rng.uniform(-0.4, 0.4)
    t = np.linspace(-half * 1.1, half * 1.1, points)
    lateral = start + np.cumsum(rng.normal(0, half * 0.08, points)) + t * np.tan(heading)
    fine = np.linspace(-half * 1.1, half * 1.1, points * 20)
    curve = np.stack([fine, np.interp(fine, t, lateral)], axis=1)  # (K, 2) along x
    if rng.random() < 0.5:
        curve = curve[:, ::-1].copy()  # run along y instead
    return curve


def _distance_to_curve(grid: Grid, curve: np.ndarray) -> np.ndarray:
    """Metres from every cell centre to the polyline ``curve: (K, 2)``, ``(n, n)``."""
    mask = np.zeros((grid.n, grid.n), dtype=bool)
    dense = np.concatenate(
        [
            np.linspace(a, b, max(2, int(np.hypot(*(b - a)) / grid.cell) + 2))
            for a, b in itertools.pairwise(curve)
        ]
    )  # (M, 2), the curve sampled at under a cell
    i, j = grid.index(dense[:, 0], dense[:, 1])
    mask[i, j] = True
    return ndimage.distance_transform_edt(~mask) * grid.cell


def _patch_mask(
    rng: np.random.Generator, grid: Grid, fraction: float, wavelength: float, allowed: np.ndarray
) -> np.ndarray:
    """Blobs covering about ``fraction`` of the ``allowed`` cells."""
    if fraction <= 0 or not allowed.any():
        return np.zeros_like(allowed)
    field = smooth_noise(rng, grid.n, grid.cell, wavelength)
    level = np.quantile(field[allowed], 1.0 - min(fraction / max(allowed.mean(), 1e-9), 1.0))
    return allowed & (field >= level)


def _flatten(
    height: np.ndarray, mask: np.ndarray, cell: float, blend: float, level: float | None = None
) -> np.ndarray:
    """Set ``mask`` to its mean (or ``level``), blended smoothly over ``blend`` metres outside."""
    target = float(height[mask].mean()) if level is None else level
    dist = ndimage.distance_transform_edt(~mask) * cell
    weight = np.clip(1.0 - dist / blend, 0.0, 1.0)
    weight = weight * weight * (3 - 2 * weight)  # smoothstep
    return height * (1 - weight) + target * weight


def build_ground(rng: np.random.Generator, grid: Grid, style: Style) -> Ground:
    """Heightfield, classes and grass of a world of ``style``."""
    x, y = grid.coords()
    half = grid.n * grid.cell / 2
    if style.relief_band is None:
        height = style.relief * smooth_noise(rng, grid.n, grid.cell, style.relief_wavelength)
    else:
        bands = sum(
            smooth_noise(rng, grid.n, grid.cell, w) for w in np.geomspace(*style.relief_band, 3)
        )  # (n, n)
        height = style.relief * bands / max(float(bands.std()), 1e-9)
    height += style.roughness * smooth_noise(rng, grid.n, grid.cell, 1.5)
    tilt_dir = rng.uniform(0, 2 * np.pi)
    height += style.tilt * (x * np.cos(tilt_dir) + y * np.sin(tilt_dir))
    for _ in range(style.gullies):
        dist = _distance_to_curve(grid, _random_curve(rng, half))
        width, depth = rng.uniform(*style.gully_width), rng.uniform(*style.gully_depth)
        height -= depth * np.clip(1 - (dist / width) ** 2, 0, None) ** 1.5
    for _ in range(style.ditches):
        a = rng.uniform(-half, half, 2)
        angle = rng.uniform(0, np.pi)
        line = a + np.outer(np.linspace(-half, half, 40), [np.cos(angle), np.sin(angle)])
        dist = _distance_to_curve(grid, line)
        height -= rng.uniform(0.4, 0.8) * np.clip(1 - dist / rng.uniform(0.6, 1.0), 0, None)
    n_mounds = rng.poisson(style.mounds * (2 * half) ** 2 / 1e4)
    for cx, cy, h, r in zip(
        rng.uniform(-half, half, n_mounds),
        rng.uniform(-half, half, n_mounds),
        rng.uniform(*style.mound_height, n_mounds),
        rng.uniform(*style.mound_radius, n_mounds),
        strict=True,
    ):
        height += h * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * (r / 2) ** 2))

    classes = np.full((grid.n, grid.n), class_id(style.base_ground), dtype=np.uint16)
    reserved = np.zeros((grid.n, grid.n), dtype=bool)  # cells patches must not overwrite
    pad_centre = None
    if style.concrete_pad is not None:
        length, width = style.concrete_pad
        # The pad lies in the first sequence's half (x < 0), where the training route begins.
        pad_centre = (
            float(rng.uniform(-0.35, -0.2) * 2 * half),
            float(rng.uniform(-0.2, 0.2) * 2 * half),
        )
        pad = (np.abs(x - pad_centre[0]) < length / 2) & (np.abs(y - pad_centre[1]) < width / 2)
        height = _flatten(height, pad, grid.cell, blend=4.0)
        classes[pad] = class_id("concrete")
        reserved |= pad
    if style.road is not None:
        road_class, road_width = style.road
        curve = _random_curve(rng, half)
        dist = _distance_to_curve(grid, curve)
        road = dist < road_width / 2
        smooth = ndimage.gaussian_filter(height, sigma=6.0 / grid.cell)
        w = np.clip(1.0 - (dist - road_width / 2) / 3.0, 0, 1)
        height = height * (1 - w) + smooth * w
        classes[road & ~reserved] = class_id(road_class)
        reserved |= road
    for _ in range(style.ponds):
        for _try in range(20):
            cx, cy = rng.uniform(-half * 0.8, half * 0.8, 2)
            rx, ry = rng.uniform(5, 10, 2)
            pond = ((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2 < 1
            if not (pond & reserved).any():
                break
        else:
            continue
        level = float(np.quantile(height[pond], 0.2)) - 0.1
        height = np.where(
            pond, level, np.minimum(height, _flatten(height, pond, grid.cell, 3.0, level + 0.15))
        )
        classes[pond] = class_id("water")
        reserved |= pond

    free = ~reserved
    if style.scree_slope is not None:  # bare rock where grass cannot hold
        gy, gx = np.gradient(ndimage.gaussian_filter(height, 1.0 / grid.cell), grid.cell)
        scree = free & (np.arctan(np.hypot(gx, gy)) > style.scree_slope)
        stones = np.abs(smooth_noise(rng, grid.n, grid.cell, 0.4))
        height = np.where(scree, height + style.rubble_relief * stones, height)
        classes[scree] = class_id("rubble")
        free &= ~scree
    for name, fraction in style.patches.items():
        wavelength = 4.0 if name == "puddle" else 7.0
        patch = _patch_mask(rng, grid, fraction, wavelength, free)
        if name == "puddle":
            lowered = ndimage.gaussian_filter(height, 1.0 / grid.cell) - 0.04
            height = np.where(patch, np.minimum(height, lowered), height)
        if name == "rubble" and style.rubble_relief > 0:  # a bed of stones
            stones = np.abs(smooth_noise(rng, grid.n, grid.cell, 0.4))
            height = np.where(patch, height + style.rubble_relief * stones, height)
        classes[patch] = class_id(name)
        free &= ~patch

    grass = np.zeros((grid.n, grid.n))
    grass_zone = (
        _patch_mask(rng, grid, style.grass_cover, 5.0, free) if (style.grass_cover < 1.0) else free
    )
    if style.base_ground != "grass":
        classes[grass_zone] = class_id("grass")
    lo, hi = style.grass_height
    u = special.ndtr(smooth_noise(rng, grid.n, grid.cell, 6.0))  # uniform-ish in [0, 1]
    grass[grass_zone] = lo + (hi - lo) * u[grass_zone]
    grass = ndimage.gaussian_filter(grass, 0.4 / grid.cell) * grass_zone  # soft grass edges
    return Ground(grid=grid, height=height, classes=classes, grass=grass, pad_centre=pad_centre)


def slope(ground: Ground) -> np.ndarray:
    """Terrain slope angle (rad) of every cell, ``(n, n)``."""
    gy, gx = np.gradient(ground.height, ground.grid.cell)
    return np.arctan(np.hypot(gx, gy))

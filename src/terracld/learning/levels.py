"""From the K learned classes to the three traversability levels (DESIGN.md §7).

Class 0 is the class of the driven terrain: traversable. Every other class c is judged by the
statistics of the cells it holds in the training frames, against the platform's limits
(``vehicle.max_step``, ``max_push_height``, ``max_slope``):

- h_c, the median over its observed cells of δz (max − min observed z in the cell, m): how
  tall what stands in the cell is;
- ρ_c, the median of √Σ̂ / δz (observed std of z over its extent): LiDAR penetration. Returns
  spread through the height (vegetation: ρ ≈ 0.29 for points uniform over δz) mean a compliant
  obstacle; returns bunched at a surface (ρ small) mean a rigid one;
- θ_c, the median normal angle θ_n of the predicted surface (rad).

    level(c) = risky            if ρ_c ≥ rigid_penetration and
                                max_push_height < h_c ≤ max_compliant_height   (brush)
               non-traversable  elif h_c > max_push_height         (too tall to push through)
                                or ρ_c < rigid_penetration and h_c > max_step  (rigid step)
                                or θ_c > θ_max and ρ_c < rigid_penetration
                                                                   (too steep, rigid)
               traversable      elif ``driven_like`` and h_c ≤ max(h_0, flat_height, h_driven)
                                (no taller than the driven class 0's cells, flat ground to
                                the platform, or what the wheels drove over: more of the same
                                ground, e.g. flat grass or gravel the prototypes split off the
                                track)
                                or ``push_through`` and ρ_c ≥ rigid_penetration and
                                h_c ≤ max_push_height   (vegetation the platform drives through)
               risky            otherwise (not the driven terrain, but passable with care)

The first line (``levels.max_compliant_height``, 2 m by default; None: ``max_push_height``,
i.e. off) is the brush: vegetation taller than the platform pushes through, but compliant and
no taller than the tallest a vehicle may drive into with care, so risky (the paper's bushes);
its θ_n is the slope of the foliage, not of the ground, so the slope test does not apply to it.
For the same reason the slope test reads rigid classes only (ρ_c < ``rigid_penetration``):
a compliant class's θ_n is the slope of the tops of what stands in its cells, grass or
bushes, not of the ground the wheels would roll on. Two check worlds found it: a meadow with
dense low bushes (issue 12's sixth pass, seed 7: its bush class, δz 0.41 m, ρ 0.27, called
too steep by its foliage, so no risky cell), and grassy hills driven by a platform that climbs
0.30 rad (seventh pass: two classes of short grass, δz 0.12–0.15 m, ρ 0.27–0.30, θ_n
0.36–0.41 rad, 95 % traversable, called too steep, validation mIoU 0.20 against 0.42
without). No table of the three worlds' benchmark models, of the six reduced-setting runs or
of the bushy check world changes (docs/history.md, sixth and seventh passes).
Trees (a median δz of 3–6 m on the simulated worlds) stay non-traversable. Without it every
bush class of the meadow (median δz 1.0–1.3 m, ρ ≈ 0.30) was non-traversable and the risky
IoU 0 (chosen on validation routes, docs/experiments.md).

θ_max = max(``max_slope``, θ_driven), θ_driven the ``levels.driven_slope_quantile`` (0.95)
of θ_n over the cells the vehicle drove (the positives of the key frames; None: θ_max =
``max_slope``). ``max_slope`` limits the tilt of the whole vehicle, while θ_n is a cell's
(0.2 m, the surface of what stands in it): on the hills the driven cells' θ_n reached 0.45 rad
at their 95th percentile, so classes of grass on slopes the vehicle had driven (median θ_n
0.40–0.42) were called too steep. A class no steeper than what was driven is not blocked by
slope, as a class no taller than the driven one is ground (``driven_like``). On flat worlds
θ_driven is ~0.1 rad and θ_max stays ``max_slope`` (chosen on validation routes,
docs/experiments.md).

``flat_height`` (``levels.flat_height``; by default ``vehicle.max_step``) is the median δz
up to which a class is ground the platform drives over, whatever class 0 is: without it a
ground class a few millimetres taller than the track's own cells became risky (the gobi
world: class 0 at h_0 = 0.024 m, a class of plain gravel at 0.027 m), and with balanced
classes the grass of 0.06–0.10 m did (docs/learning.md, chosen on validation routes).

h_driven is the ``levels.driven_height_quantile`` (0.95, the slope's quantile) of δz over the
driven cells (None: not used). Class 0's median is the typical track cell; on the hills the
wheels drove through grass of varying height (δz of 0.26 m at the median of the driven cells,
0.56 m at their 95th percentile), so the classes of the taller grass beside the track (median
δz 0.4–0.5 m, compliant) were risky, though the vehicle had driven the like of them and the
ground truth calls them traversable. On the meadow and the gobi the quantile (0.24 m, 0.05 m)
is below ``flat_height`` and changes nothing (chosen on validation routes,
docs/history.md, sixth pass).

``push_through`` (``levels.push_through``, on by default) reads ``max_push_height`` as its
definition: the tallest compliant vegetation the platform drives through. A compliant class no
taller than it is traversable, not risky, however short the driven terrain was. Without it the
rule set a compliant class taller than the ground line (which follows ``max_step``) risky, and
the class split at the step: a check world with a small UGV (``max_step`` 0.15 m, check world
3) had its common grass class, median δz 0.165 m, ρ 0.23, 90 % traversable, called risky, and
242 818 of its validation route's 341 888 traversable cells with it (validation mIoU 0.27 →
0.47 with it; on the bushy check world a class of grass and bush edges, 0.39 m, 69 %
traversable, 0.45 → 0.47; no other table of the eleven worlds changes; chosen on their
validation routes, docs/history.md, thirteenth pass). Rigid classes keep the step line.
Its price: a class of bushes under the push height is traversable too (check world 7's bushes,
0.34 m under a 3 m vehicle's 0.8 m, at one refit seed of three: −0.056 there, +0.20 to +0.22
summed over the eleven worlds at each seed; fourteenth pass).

A statistic whose channel the feature map lacks (e.g. θ_n in BEV inputs) is left out of the
rule. ``mapping`` in the configuration overrides the rule with an explicit level per class.

**Cells beyond the drive** (``levels.beyond_drive_factor``, 2 by default; None: off). The
table gives a level per class; a class learnt from the training route holds only the terrain
that route showed. After the table, a cell whose travel cost c (the rule baseline's: slope,
step and roughness, each scaled by its ``levels.beyond_drive_quantile`` (0.99) over the driven
cells of the key frames) exceeds ``factor`` times the same quantile of c over those cells is
non-traversable, whatever its class, but for the brush cells of a risky class: compliant
(√Σ̂ / δz ≥ ``rigid_penetration``) and no taller than ``max_compliant_height``, the brush line
cell by cell (:func:`cell_levels`; off with the brush line). The scales are fitted once, at
training, from the key frames' positives, and saved in ``model.pt`` (``drive_limit``); a model
written without them gets the table alone. Why: the hills' training route passed almost no
obstacles (0.3 % of its key frames' cells beyond the rule's non-traversable threshold, against
9 % on the validation route), so no class learnt there holds trees, rocks or scree (chosen on
validation routes, docs/history.md, fifth pass).

**Risky cells where no class is risky** (``levels.risky_cells``, ``without_risky_class`` by
default; ``always``; ``never``). When the table has no risky class, the partition set no class
of bushes apart (a drive that passed few: the hills', check worlds 2, 5 and 8), and they sit in
ground classes as a minority. Then, after the limit, a cell still traversable that is brush
(:func:`brush_cells`) and taller than the rule's ground line max(h_0, flat_height, h_driven)
(:func:`ground_line`) is risky: the compliant lines of the rule above, read cell by cell.
Its line stays the ground line with ``push_through``: a cell is one patch of what stands in
it, not a class's median, and the line at ``max_push_height`` lost 0.033 validation mIoU on
check world 5 (its risky cells all gone) for at most +0.012 elsewhere (check world 8;
thirteenth pass).
Where a class is risky the table decides (cell by cell the rule would add the tall grass and
bush edges the partition put with the ground: validation lower by up to 0.014 on seven worlds).
Chosen on the validation routes of eleven worlds at three refit seeds: +0.18 summed, no world
lower by more than 0.0001 (docs/history.md, eleventh pass).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from terracld.baselines.rule import RuleModel, fit_rule
from terracld.data.ontology import Level

LEVEL_BY_NAME = {
    "traversable": Level.TRAVERSABLE,
    "risky": Level.RISKY,
    "non_traversable": Level.NON_TRAVERSABLE,
}


@dataclass(frozen=True)
class ClassStatistics:
    cells: np.ndarray  # (K,) observed cells of each class
    height: np.ndarray  # (K,) m, median δz; NaN for an empty class or without the channel
    penetration: np.ndarray  # (K,) median √Σ̂ / δz
    slope: np.ndarray  # (K,) rad, median θ_n

    def as_dict(self) -> dict[str, list[float]]:
        return {k: [float(v) for v in getattr(self, k)] for k in self.__dataclass_fields__}


def class_statistics(
    features: Sequence[np.ndarray],  # each (C, n, n), last channel the observed mask
    classes: Sequence[np.ndarray],  # each (n, n) int, the predicted class per cell
    channels: Sequence[str],
    k: int,
) -> ClassStatistics:
    """Per-class medians over the observed cells of all the frames given."""
    names = list(channels)
    cls = np.concatenate([c.ravel() for c in classes])  # (P,)
    obs = np.concatenate([f[-1].ravel() > 0 for f in features])  # (P,)

    def channel(name: str) -> np.ndarray | None:
        if name not in names:
            return None
        return np.concatenate([f[names.index(name)].ravel() for f in features])  # (P,)

    dz, var, normal = channel("dz"), channel("var_obs"), channel("normal_angle")
    pen = None
    if dz is not None and var is not None:
        pen = np.sqrt(np.maximum(var, 0.0)) / np.maximum(dz, 1e-3)
    out = {name: np.full(k, np.nan) for name in ("height", "penetration", "slope")}
    cells = np.zeros(k, np.int64)
    for c in range(k):  # K is a handful: a loop over classes, not cells
        sel = obs & (cls == c)
        cells[c] = int(sel.sum())
        if not cells[c]:
            continue
        for name, values in (("height", dz), ("penetration", pen), ("slope", normal)):
            if values is not None:
                out[name][c] = float(np.median(values[sel]))
    return ClassStatistics(cells, out["height"], out["penetration"], out["slope"])


def levels_from_statistics(
    stats: ClassStatistics,
    max_step: float,
    max_push_height: float,
    max_slope: float,
    rigid_penetration: float,
    driven_like: bool = True,
    flat_height: float = 0.0,
    max_compliant_height: float | None = None,
    driven_slope: float = float("nan"),
    driven_height: float = float("nan"),
    push_through: bool = False,
) -> list[Level]:
    """The rule of the module docstring: a level per class, class 0 traversable.
    ``max_compliant_height`` None: no brush line (compliant classes taller than
    ``max_push_height`` are non-traversable); ``driven_slope`` NaN: θ_max = ``max_slope``;
    ``driven_height`` NaN: h_driven is not used; ``push_through`` False (each line off by default
    here, on in the configuration): a compliant class over the ground line is risky up to
    ``max_push_height``."""
    brush_top = max_push_height if max_compliant_height is None else max_compliant_height
    max_slope = float(np.fmax(max_slope, driven_slope))
    levels = [Level.TRAVERSABLE]
    for c in range(1, len(stats.cells)):
        h, rho, theta = stats.height[c], stats.penetration[c], stats.slope[c]
        if rho >= rigid_penetration and max_push_height < h <= brush_top:  # NaN: False
            levels.append(Level.RISKY)
            continue
        compliant = rho >= rigid_penetration  # θ_n: the slope of what stands, not the ground's
        blocked = (
            (h > max_push_height)
            or (rho < rigid_penetration and h > max_step)
            or (theta > max_slope and not compliant)
        )  # NaN compares False: a missing statistic never blocks
        ground = ground_line(stats.height[0], flat_height, driven_height)
        like_driven = driven_like and bool(h <= ground)  # NaN h: no
        pushed = push_through and compliant and bool(h <= max_push_height)
        if blocked:
            levels.append(Level.NON_TRAVERSABLE)
        else:
            levels.append(Level.TRAVERSABLE if like_driven or pushed else Level.RISKY)
    return levels


def ground_line(h0: float, flat_height: float, driven_height: float) -> float:
    """m: the rule's ground line max(h_0, flat_height, h_driven), NaNs left out: a compliant
    class (or, with ``levels.risky_cells``, a brush cell) no taller than it is ground."""
    return float(np.fmax(np.fmax(h0, flat_height), driven_height))


def driven_quantile(
    features: Sequence[np.ndarray],  # each (C, n, n), last channel the observed mask
    positives: Sequence[np.ndarray],  # each (n, n) bool, the driven cells
    channels: Sequence[str],
    channel: str,
    quantile: float,
) -> float:
    """The ``quantile`` of ``channel`` over the observed driven cells (NaN without the channel
    or without such cells): θ_driven (``normal_angle``) and h_driven (``dz``) of the module
    docstring."""
    names = list(channels)
    if channel not in names:
        return float("nan")
    c = names.index(channel)
    values = np.concatenate(
        [f[c][np.asarray(p, bool) & (f[-1] > 0)] for f, p in zip(features, positives, strict=True)]
    )
    return float(np.quantile(values, quantile)) if len(values) else float("nan")


def flat_height_of(vehicle: Any, levels: Any) -> float:
    """m: ``levels.flat_height``, None meaning ``vehicle.max_step``."""
    return float(vehicle.max_step if levels.flat_height is None else levels.flat_height)


def levels_from_config(
    stats: ClassStatistics,
    vehicle: Any,
    levels: Any,
    driven: float = float("nan"),
    driven_h: float = float("nan"),
) -> list[Level]:
    """The rule with the platform's limits (``vehicle``) and the ``levels`` section's settings;
    ``levels.flat_height`` None is ``vehicle.max_step``; ``driven`` is θ_driven and
    ``driven_h`` h_driven (NaN: none; each ignored when its quantile setting is None)."""
    flat = flat_height_of(vehicle, levels)
    nan = float("nan")
    return levels_from_statistics(
        stats,
        vehicle.max_step,
        vehicle.max_push_height,
        vehicle.max_slope,
        levels.rigid_penetration,
        levels.driven_like,
        flat,
        levels.max_compliant_height,
        driven if levels.driven_slope_quantile is not None else nan,
        driven_h if levels.driven_height_quantile is not None else nan,
        levels.push_through,
    )


def explicit_levels(mapping: Sequence[str], k: int) -> list[Level]:
    """The user's level names, one per class."""
    if len(mapping) != k:
        raise ValueError(f"levels.mapping has {len(mapping)} entries for K = {k} classes")
    return [LEVEL_BY_NAME[name] for name in mapping]


def level_map(classes: np.ndarray, levels: Sequence[int], unknown: int = 255) -> np.ndarray:
    """Per-cell level ``(n, n)`` uint8 from per-cell classes (``unknown`` stays unknown)."""
    lut = np.full(256, Level.UNKNOWN, np.uint8)
    lut[: len(levels)] = np.asarray(levels, np.uint8)
    out = lut[np.clip(classes, 0, 255).astype(np.int64)]
    out[classes == unknown] = Level.UNKNOWN
    return out


@dataclass(frozen=True)
class DriveLimit:
    """The travel cost of the rule baseline (``baselines/rule.py``), scaled on the driven cells.

    ``scales`` are the ``quantile`` of the slope, step and roughness terms over the driven cells
    of the key frames, ``threshold`` the ``quantile`` of the summed cost over them. A cell whose
    cost exceeds ``factor · threshold`` lies far past anything the vehicle drove.
    """

    scales: tuple[float, float, float]  # q_θ (rad), q_s (m), q_r (m)
    quantile: float
    threshold: float

    def as_dict(self) -> dict[str, Any]:
        return {"scales": list(self.scales), "quantile": self.quantile, "threshold": self.threshold}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DriveLimit:
        scales = tuple(float(s) for s in d["scales"])
        return cls(scales, float(d["quantile"]), float(d["threshold"]))  # type: ignore[arg-type]

    def cost(self, features: np.ndarray, channels: Sequence[str]) -> np.ndarray:
        """``(n, n)`` the travel cost of every cell of ``features (C, n, n)``."""
        return RuleModel(self.scales, self.threshold, self.threshold).cost(
            features, tuple(channels)
        )

    def beyond(self, features: np.ndarray, channels: Sequence[str], factor: float) -> np.ndarray:
        """``(n, n)`` bool: the cells of ``features (C, n, n)`` whose cost exceeds
        ``factor · threshold``."""
        return self.cost(features, channels) > factor * self.threshold


def drive_limit(
    features: Sequence[np.ndarray],  # each (C, n, n)
    positives: Sequence[np.ndarray],  # each (n, n) bool, the driven cells
    channels: Sequence[str],
    quantile: float,
) -> DriveLimit | None:
    """The :class:`DriveLimit` of the driven cells (None when no driven cell has an elevation)."""
    try:
        rule = fit_rule(list(features), list(positives), tuple(channels), quantile, 1.0)
    except ValueError:
        return None
    return DriveLimit(rule.scales, quantile, rule.t_traversable)


def drive_limit_problem(
    limit: DriveLimit,
    features: Sequence[np.ndarray],  # each (C, n, n), key frames
    classes: Sequence[np.ndarray],  # each (n, n), their classes (255 = none)
    levels: Sequence[int],  # the class table
    channels: Sequence[str],
    factor: float,
    max_share: float,
) -> str | None:
    """Why the per-cell limit should stay off, or None: on the key frames it would set more
    than ``max_share`` of the observed cells of the traversable classes other than class 0
    non-traversable. Class 0 is the driven terrain, the cells the limit is fitted on; the other
    ground classes are where the table and the limit can disagree. When the limit overrides the
    table on most of that ground, the driven cells are far smoother than the terrain around
    them (a drive on a flat pad gives scales of a few mm)."""
    table = np.full(256, Level.UNKNOWN, np.uint8)
    table[: len(levels)] = levels
    table[0] = Level.UNKNOWN  # class 0: the driven terrain itself
    beyond = ground = 0
    for f, c in zip(features, classes, strict=True):
        trav = (f[-1] > 0) & (table[np.asarray(c, np.intp)] == Level.TRAVERSABLE)
        beyond += int((limit.beyond(f, channels, factor) & trav).sum())
        ground += int(trav.sum())
    share = beyond / max(ground, 1)
    if share <= max_share:
        return None
    q_theta, q_step, q_rough = limit.scales
    return (
        f"the per-cell limit would set {share:.0%} of the key frames' cells of traversable "
        f"classes other than the driven one non-traversable (over "
        f"levels.beyond_drive_max_share {max_share:g}): the driven cells are far smoother than "
        f"the terrain around them (their {limit.quantile:g} quantiles: slope {q_theta:.3g} "
        f"rad, step {q_step:.3g} m, roughness {q_rough:.3g} m), so the model leaves it off; "
        f"train on a drive over the terrain to map"
    )


def brush_cells(
    features: np.ndarray, channels: Sequence[str], rigid_penetration: float, top: float
) -> np.ndarray:
    """``(n, n)`` bool: observed cells that are brush by the rule's brush line, cell by cell:
    compliant (√Σ̂ / δz ≥ ``rigid_penetration``) and no taller than ``top`` (δz, m). All False
    without the δz or Σ̂ channel."""
    names = list(channels)
    if "dz" not in names or "var_obs" not in names:
        return np.zeros(features.shape[1:], bool)
    dz = features[names.index("dz")]
    rho = np.sqrt(np.maximum(features[names.index("var_obs")], 0.0)) / np.maximum(dz, 1e-3)
    return (features[-1] > 0) & (rho >= rigid_penetration) & (dz <= top)


def cell_levels(
    classes: np.ndarray,  # (n, n) uint8, 255 = unknown
    levels: Sequence[int],
    features: np.ndarray | None = None,  # (C, n, n), for the per-cell limit
    channels: Sequence[str] = (),
    limit: DriveLimit | None = None,
    factor: float | None = None,
    brush: tuple[float, float] | None = None,  # (rigid_penetration, max_compliant_height)
    risky_above: float | None = None,  # m, the ground line, for the risky cells
) -> np.ndarray:
    """Per-cell level ``(n, n)`` uint8: the class table (:func:`level_map`), then, with a
    ``limit`` and a ``factor``, every known cell beyond the drive non-traversable, except,
    with ``brush``, the brush cells (:func:`brush_cells`) of classes the table calls risky;
    then, with ``risky_above`` and ``brush``, the cells still traversable that are brush
    taller (δz) than ``risky_above`` risky (``levels.risky_cells``, module docstring)."""
    out = level_map(classes, levels)
    use_limit = limit is not None and factor is not None
    use_risky = risky_above is not None and brush is not None and "dz" in channels
    if features is None or not (use_limit or use_risky):
        return out
    is_brush = None if brush is None else brush_cells(features, channels, *brush)  # (n, n)
    if use_limit:
        beyond = (out != Level.UNKNOWN) & limit.beyond(features, channels, factor)
        if is_brush is not None:
            beyond &= ~((out == Level.RISKY) & is_brush)
        out[beyond] = Level.NON_TRAVERSABLE
    if use_risky:
        tall = features[list(channels).index("dz")] > risky_above
        out[(out == Level.TRAVERSABLE) & tall & is_brush] = Level.RISKY
    return out

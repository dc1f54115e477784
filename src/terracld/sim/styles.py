"""The world styles: terrain and object parameters of ``meadow``, ``gobi`` and ``hills``.

:func:`resolve_style` applies the scaling of :class:`~terracld.sim.config.WorldConfig`.
Densities are objects per hectare, sizes in metres as (low, high) ranges drawn uniformly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from terracld.sim.config import WorldConfig

Range = tuple[float, float]


@dataclass(frozen=True)
class ObjectKind:
    """One kind of object: how many, how big, and how it is built (see objects.py)."""

    density: float  # objects per hectare
    height: Range  # m, top above the ground
    radius: Range  # m, horizontal half-size
    clustered: float = 0.0  # fraction placed in groves rather than uniformly


@dataclass(frozen=True)
class Style:
    relief: float  # m, std of the rolling terrain
    relief_wavelength: float  # m
    roughness: float  # m, std of the fine terrain detail (wavelength ~1.5 m)
    tilt: float  # rise per metre of a large planar slope across the world
    base_ground: str  # class of bare ground
    grass_cover: float  # fraction of the ground under grass
    grass_height: Range  # m, grass height, varying smoothly
    patches: dict[str, float]  # ground class -> fraction of the ground in patches of it
    concrete_pad: Range | None  # m, (length, width) of a concrete pad where routes begin
    road: tuple[str, float] | None  # (class, width m) of a paved road across the world
    groves: float  # groves per hectare: clustered objects gather around them
    grove_radius: float  # m, std of an object's offset from its grove's centre
    canopy_bottom: Range  # m, lowest foliage of a tree above the ground
    ponds: int  # bodies of open water
    gullies: int  # winding channels
    gully_depth: Range  # m
    gully_width: Range  # m, half-width
    ditches: int  # straight narrow trenches
    mounds: float  # per hectare
    mound_height: Range  # m
    mound_radius: Range  # m
    objects: dict[str, ObjectKind] = field(default_factory=dict)
    # m, std of the stones (bumps ~0.4 m wide) on ``rubble`` ground patches
    rubble_relief: float = 0.0
    # m, (shortest, longest) wavelength of three relief bands, in place of relief_wavelength
    relief_band: Range | None = None
    # rad: ground steeper than this is grassless scree of class ``rubble``; None: none
    scree_slope: float | None = None


MEADOW = Style(
    relief=0.5,
    relief_wavelength=45.0,
    roughness=0.015,
    tilt=0.0,
    base_ground="grass",
    grass_cover=1.0,
    grass_height=(0.1, 0.5),
    patches={"dirt": 0.05, "mud": 0.008, "puddle": 0.07},
    concrete_pad=(30.0, 22.0),
    road=("concrete", 5.0),
    groves=3.0,
    grove_radius=7.0,
    canopy_bottom=(0.4, 3.0),
    ponds=1,
    gullies=0,
    gully_depth=(0.3, 0.6),
    gully_width=(1.5, 3.0),
    ditches=0,
    mounds=0.0,
    mound_height=(0.3, 1.0),
    mound_radius=(2.0, 5.0),
    objects={
        "tree": ObjectKind(density=55.0, height=(4.0, 10.0), radius=(1.8, 4.0), clustered=0.85),
        "tall_bush": ObjectKind(density=40.0, height=(1.0, 2.4), radius=(0.6, 1.6), clustered=0.6),
        "low_bush": ObjectKind(density=40.0, height=(0.3, 0.6), radius=(0.4, 1.0), clustered=0.3),
        "fence": ObjectKind(density=1.5, height=(1.1, 1.5), radius=(10.0, 30.0)),
        "log": ObjectKind(density=2.0, height=(0.25, 0.5), radius=(1.0, 3.0)),
        "rock": ObjectKind(density=0.5, height=(0.2, 0.6), radius=(0.3, 0.7)),
        "pole": ObjectKind(density=0.3, height=(3.0, 6.0), radius=(0.08, 0.15)),
    },
)

GOBI = Style(
    relief=1.2,
    relief_wavelength=60.0,
    roughness=0.03,
    tilt=0.04,
    base_ground="dirt",
    grass_cover=0.08,
    grass_height=(0.05, 0.2),
    patches={"rubble": 0.03},
    rubble_relief=0.1,
    concrete_pad=None,
    road=None,
    groves=0.5,
    grove_radius=6.0,
    canopy_bottom=(0.5, 1.0),
    ponds=0,
    gullies=3,
    gully_depth=(0.6, 1.6),
    gully_width=(2.0, 5.0),
    ditches=2,
    mounds=3.0,
    mound_height=(0.4, 2.0),
    mound_radius=(2.0, 6.0),
    objects={
        "tall_bush": ObjectKind(density=3.0, height=(0.8, 1.5), radius=(0.5, 1.2), clustered=0.5),
        "low_bush": ObjectKind(density=30.0, height=(0.2, 0.5), radius=(0.2, 0.6), clustered=0.3),
        "rock": ObjectKind(density=12.0, height=(0.15, 1.0), radius=(0.2, 1.2)),
    },
)

HILLS = Style(
    relief=1.5,
    relief_wavelength=30.0,
    relief_band=(20.0, 40.0),
    roughness=0.02,
    tilt=0.0,
    base_ground="dirt",
    grass_cover=0.85,
    grass_height=(0.05, 0.7),
    patches={"rubble": 0.01},
    rubble_relief=0.1,
    scree_slope=0.38,  # a little past the default vehicle.max_slope (0.35 rad)
    concrete_pad=None,
    road=None,
    groves=2.0,
    grove_radius=6.0,
    canopy_bottom=(0.4, 3.0),
    ponds=0,
    gullies=1,
    gully_depth=(0.4, 0.8),
    gully_width=(1.5, 3.0),
    ditches=0,
    mounds=3.0,  # knolls whose flanks pass the platform's slope limit
    mound_height=(0.8, 2.5),
    mound_radius=(3.0, 8.0),
    objects={
        "tree": ObjectKind(density=25.0, height=(4.0, 10.0), radius=(1.8, 3.5), clustered=0.8),
        "tall_bush": ObjectKind(density=40.0, height=(1.0, 2.2), radius=(0.6, 1.4), clustered=0.5),
        "low_bush": ObjectKind(density=70.0, height=(0.3, 0.6), radius=(0.4, 1.0), clustered=0.3),
        "log": ObjectKind(density=1.0, height=(0.25, 0.5), radius=(1.0, 3.0)),
        "rock": ObjectKind(density=15.0, height=(0.15, 1.0), radius=(0.2, 1.0)),
    },
)

STYLES: dict[str, Style] = {"meadow": MEADOW, "gobi": GOBI, "hills": HILLS}

# Every kind an object config may name; a style may leave some out (density 0).
KINDS = ("tree", "tall_bush", "low_bush", "fence", "log", "rock", "pole")


def resolve_style(config: WorldConfig) -> Style:
    """The style of ``config.style`` with the config's relief, density and size applied."""
    from terracld.errors import ConfigError

    style = STYLES[config.style]
    unknown = sorted(set(config.densities) - set(KINDS))
    if unknown:
        raise ConfigError(f"world.densities: unknown kind(s) {unknown}; known: {list(KINDS)}")
    objects = {}
    for kind in KINDS:
        base = style.objects.get(kind, ObjectKind(density=0.0, height=(1.0, 1.0), radius=(1, 1)))
        density = config.densities.get(kind, base.density * config.density)
        s = config.size_scale
        objects[kind] = replace(
            base,
            density=density,
            height=(base.height[0] * s, base.height[1] * s),
            radius=(base.radius[0] * s, base.radius[1] * s),
        )
    return replace(
        style,
        relief=style.relief if config.relief is None else config.relief,
        relief_wavelength=(
            style.relief_wavelength
            if config.relief_wavelength is None
            else config.relief_wavelength
        ),
        relief_band=style.relief_band if config.relief_wavelength is None else None,
        mounds=style.mounds * config.density,
        objects=objects,
    )

"""Semantic ontologies (id -> name) and the class -> traversability-level tables.

Both are named data: configuration can replace them. The RELLIS-3D ids are the dataset's own;
the level rule is the paper's (IV-B, docs/design.md §8): a cell whose labelled points are all in
``traversable`` is traversable, all in ``risky`` is risky, anything else is non-traversable;
``ignored`` points (void) are dropped before the rule and a cell with none left is unknown.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class Level(IntEnum):
    """Traversability levels of the output map; UNKNOWN cells are not scored."""

    TRAVERSABLE = 0
    RISKY = 1
    NON_TRAVERSABLE = 2
    UNKNOWN = 255


NO_CLASS = 255  # the class of a cell a method left without one (no elevation, not observed)

LEVEL_NAMES = {
    Level.TRAVERSABLE: "traversable",
    Level.RISKY: "risky",
    Level.NON_TRAVERSABLE: "non_traversable",
}


# RELLIS-3D ontology (Jiang et al. 2021), semantic id -> name.
RELLIS3D: dict[int, str] = {
    0: "void",
    1: "dirt",
    3: "grass",
    4: "tree",
    5: "pole",
    6: "water",
    7: "sky",
    8: "vehicle",
    9: "object",
    10: "asphalt",
    12: "building",
    15: "log",
    17: "person",
    18: "fence",
    19: "bush",
    23: "concrete",
    27: "barrier",
    31: "puddle",
    33: "mud",
    34: "rubble",
}

# SemanticKITTI ontology (Behley et al. 2019), semantic id -> name.
SEMANTICKITTI: dict[int, str] = {
    0: "unlabeled",
    1: "outlier",
    10: "car",
    11: "bicycle",
    13: "bus",
    15: "motorcycle",
    16: "on-rails",
    18: "truck",
    20: "other-vehicle",
    30: "person",
    31: "bicyclist",
    32: "motorcyclist",
    40: "road",
    44: "parking",
    48: "sidewalk",
    49: "other-ground",
    50: "building",
    51: "fence",
    52: "other-structure",
    60: "lane-marking",
    70: "vegetation",
    71: "trunk",
    72: "terrain",
    80: "pole",
    81: "traffic-sign",
    99: "other-object",
    252: "moving-car",
    253: "moving-bicyclist",
    254: "moving-person",
    255: "moving-motorcyclist",
    256: "moving-on-rails",
    257: "moving-bus",
    258: "moving-truck",
    259: "moving-other-vehicle",
}

ONTOLOGIES: dict[str, dict[int, str]] = {"rellis3d": RELLIS3D, "semantickitti": SEMANTICKITTI}


@dataclass(frozen=True)
class LevelTable:
    """Class names -> traversability level, the rule of docs/design.md §8."""

    traversable: tuple[str, ...]
    risky: tuple[str, ...]
    ignored: tuple[str, ...] = field(default=())


# The paper's grouping for RELLIS-3D (IV-B).
RELLIS3D_LEVELS = LevelTable(
    traversable=("grass", "puddle", "asphalt", "concrete"),
    risky=("bush", "fence"),
    ignored=("void",),
)

# SemanticKITTI for its road car (docs/decisions/semantickitti-levels.md): ground it can roll on
# is traversable, vegetation (compliant) risky, every rigid object and road user an obstacle.
SEMANTICKITTI_LEVELS = LevelTable(
    traversable=("road", "parking", "sidewalk", "other-ground", "lane-marking", "terrain"),
    risky=("vegetation",),
    ignored=("unlabeled", "outlier"),
)

LEVEL_TABLES: dict[str, LevelTable] = {
    "rellis3d": RELLIS3D_LEVELS,
    "semantickitti": SEMANTICKITTI_LEVELS,
}


@dataclass(frozen=True)
class Ontology:
    """An id -> name table with lookups by name and a per-id level code."""

    names: dict[int, str]

    def id_of(self, name: str) -> int:
        for key, value in self.names.items():
            if value == name:
                return key
        raise KeyError(f"class {name!r} is not in this ontology")

    def name_of(self, class_id: int) -> str:
        return self.names.get(int(class_id), f"unknown-{int(class_id)}")

    def point_level_lut(self, table: LevelTable, size: int = 1 << 16) -> np.ndarray:
        """A lookup table id -> per-point code: 0 traversable, 1 risky, 2 other, 255 ignored;
        ids not in the ontology are 'other'."""
        for name in (*table.traversable, *table.risky, *table.ignored):
            self.id_of(name)  # raises on a name this ontology does not have
        lut = np.full(size, Level.NON_TRAVERSABLE, dtype=np.uint8)
        for name in table.traversable:
            lut[self.id_of(name)] = Level.TRAVERSABLE
        for name in table.risky:
            lut[self.id_of(name)] = Level.RISKY
        for name in table.ignored:
            lut[self.id_of(name)] = Level.UNKNOWN
        return lut


def get_ontology(name: str) -> Ontology:
    try:
        return Ontology(ONTOLOGIES[name])
    except KeyError:
        raise KeyError(f"unknown ontology {name!r}; known: {', '.join(ONTOLOGIES)}") from None

"""Config -> reader: the one place that reads the data sections of the configuration."""

from __future__ import annotations

from pathlib import Path

from terracld.config import DataConfig, GroundTruthConfig
from terracld.data.base import DatasetReader, open_dataset
from terracld.data.ontology import LEVEL_TABLES, LevelTable, get_ontology
from terracld.errors import ConfigError


def open_from_config(
    root: str | Path, data: DataConfig, ground_truth: GroundTruthConfig | None = None
) -> DatasetReader:
    """Open ``root`` with the reader, ontology and level table the configuration names."""
    ontology = get_ontology(data.ontology) if data.ontology else None
    levels = None
    if ground_truth is not None and any(
        v is not None for v in (ground_truth.traversable, ground_truth.risky, ground_truth.ignored)
    ):
        default = LEVEL_TABLES.get(data.ontology or data.reader)
        levels = LevelTable(
            traversable=tuple(ground_truth.traversable or (default.traversable if default else ())),
            risky=tuple(ground_truth.risky or (default.risky if default else ())),
            ignored=tuple(ground_truth.ignored or (default.ignored if default else ())),
        )
    dataset = open_dataset(
        root, reader=data.reader, keep_padding=data.keep_padding, ontology=ontology, levels=levels
    )
    try:  # an unknown class name in the level table is a configuration error
        dataset.ontology.point_level_lut(dataset.levels)
    except KeyError as exc:
        raise ConfigError(f"ground_truth class lists: {exc.args[0]}") from None
    return dataset

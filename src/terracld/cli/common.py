"""Options and helpers shared by the commands."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

ConfigOption = Annotated[
    Path | None,
    typer.Option("--config", "-c", help="YAML file of configuration sections (see configs/)."),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override one value, e.g. --set grid.cell_size=0.1 (repeatable; read as YAML).",
    ),
]
ReaderOption = Annotated[
    str | None,
    typer.Option(
        "--reader", help="Dataset layout: auto, rellis3d, semantickitti or rosbag (data.reader)."
    ),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")]
LevelsOption = Annotated[
    Path | None,
    typer.Option(
        "--levels",
        help="A levels file (`terracld classes` writes one): the level of each learned class, "
        "in place of the model's own table (levels.mapping).",
    ),
]


def setup_logging(verbose: bool = False) -> None:
    """Warnings (e.g. dropped NaN points) on stderr, one line each: ``terracld: warning: …``."""
    import sys

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("terracld: %(levelname_lower)s: %(message)s"))
    handler.addFilter(_lower_level)
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING, handlers=[handler], force=True
    )


def _lower_level(record: logging.LogRecord) -> bool:
    record.levelname_lower = record.levelname.lower()
    return True


def resolve_config(
    config: Path | None,
    overrides: list[str] | None,
    reader: str | None = None,
    levels: Path | None = None,
):
    """The validated TerraConfig of a command's ``--config``, ``--set``, ``--reader`` and
    ``--levels`` (a levels file, read into ``levels.mapping``)."""
    import json

    from terracld.config import load_config

    extra = list(overrides or [])
    if reader is not None:
        extra.insert(0, f"data.reader={reader}")
    if levels is not None:
        from terracld.levels.file import read_levels_file

        extra.append(f"levels.mapping={json.dumps(read_levels_file(levels))}")
    return load_config(config, extra)

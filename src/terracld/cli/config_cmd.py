"""``terracld config``: print the resolved configuration."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import ConfigOption, SetOption


def show_config(
    config: ConfigOption = None,
    set_: SetOption = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Write it to this file instead.")
    ] = None,
) -> None:
    """Print the configuration (defaults, --config file, --set overrides) as YAML, validated."""
    from terracld.cli.common import resolve_config
    from terracld.config import config_to_yaml
    from terracld.io import atomic_write_text

    text = config_to_yaml(resolve_config(config, set_))
    if out is None:
        typer.echo(text, nl=False)
    else:
        atomic_write_text(out, text)

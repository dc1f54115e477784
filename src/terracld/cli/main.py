"""The ``terracld`` command: a thin typer app; each command lives in its own module.

Commands import their heavy dependencies inside the function, so ``terracld --help`` is fast.
Every :class:`~terracld.errors.TerraError` becomes one line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib
import sys

import typer

from terracld.errors import TerraError

app = typer.Typer(
    name="terracld",
    help="Self-supervised off-road traversability from driving experience.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# (command name, module in terracld.cli, function name). Add a line to add a command.
COMMANDS: list[tuple[str, str, str]] = [
    ("info", "info", "info"),
    ("simulate", "simulate", "simulate"),
    ("config", "config_cmd", "show_config"),
    ("convert", "convert", "convert"),
    ("experiment", "experiment", "experiment"),
    ("ablation", "experiment", "ablation"),
    ("demo", "demo", "demo"),
    ("label", "label", "label"),
    ("ground-truth", "ground_truth", "ground_truth"),
    ("build-maps", "build_maps", "build_maps"),
    ("train", "train", "train"),
    ("predict", "predict", "predict"),
    ("stream", "stream", "stream"),
]

for _name, _module, _func in COMMANDS:
    _mod = importlib.import_module(f"terracld.cli.{_module}")
    app.command(_name)(getattr(_mod, _func))


def main() -> None:
    """Entry point of the console script: run the app, turning input errors into one line."""
    try:
        app()  # standalone: click reports usage errors itself and exits with status 2
    except TerraError as exc:
        typer.echo(f"terracld: error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("terracld: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()

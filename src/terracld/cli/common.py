"""Options and helpers shared by the commands."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import logging
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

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
DataArgument = Annotated[Path, typer.Argument(help="Dataset root (or one sequence folder).")]
OutOption = Annotated[Path, typer.Option("--out", "-o", help="Output folder.")]
FramesOption = Annotated[
    str, typer.Option("--frames", "-f", help="Frames: all, 0-49, 0:2000:40, 1,5,9.")
]
SeqOption = Annotated[str | None, typer.Option("--seq", "-s", help="Sequence.")]


def model_file(path: Path | None) -> Path | None:
    """``path``, or the ``model.pt`` inside it where ``path`` is a run's folder."""
    if path is not None and path.is_dir() and (path / "model.pt").is_file():
        return path / "model.pt"
    return path


def require_model_file(path: Path) -> None:
    """Raise a one-line InputError unless ``path`` is a file (``model_file`` has resolved a
    run's folder)."""
    from terracld.errors import InputError

    if path.is_dir():
        raise InputError(path, "a folder without model.pt (a training run's folder holds one)")
    if not path.is_file():
        raise InputError(path, "model file not found")


MODEL_HELP = "model.pt of a training run (or the run's folder)."
ModelOption = Annotated[Path, typer.Option("--model", "-m", callback=model_file, help=MODEL_HELP)]
PriorOption = Annotated[
    Path | None,
    typer.Option(
        "--model", "-m", callback=model_file, help=MODEL_HELP[:-1] + "; with --learn: a prior."
    ),
]
MapsOption = Annotated[
    Path | None, typer.Option("--maps", help="A build-maps folder holding F_t of the frames.")
]
EpochsOption = Annotated[int | None, typer.Option("--epochs", help="learning.epochs.")]
StudentOption = Annotated[
    bool,
    typer.Option(
        "--student/--no-student",
        help="Write student.pt beside the trained model.pt: the fast predictor of terracld "
        "stream (distill.with_training).",
    ),
]
NO_STUDENT = ("distill.with_training=false",)


def student_overrides(student: bool) -> tuple[str, ...]:
    """The ``--set`` of ``--no-student``."""
    return () if student else NO_STUDENT


LevelsOption = Annotated[
    Path | None,
    typer.Option(
        "--levels",
        help="A levels file (`terracld classes` writes one): the level of each learned class, "
        "in place of the model's own table (levels.mapping); `experiment` applies it to the "
        "model it trains.",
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


@dataclasses.dataclass(frozen=True)
class Shared:
    """The options that end a command's list, in the order of its help."""

    reader: ReaderOption = None
    levels_file: LevelsOption = None
    config: ConfigOption = None
    set_: SetOption = None
    quiet: QuietOption = False

    def resolve(self, *overrides: str):
        """The validated TerraConfig of these options, ``overrides`` applied after ``--set``."""
        extra = [*(self.set_ or []), *overrides]
        return resolve_config(self.config, extra, self.reader, self.levels_file)


def shared_options(
    *, reader: bool = True, levels: bool = False
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """The command with its parameter ``shared: Shared`` shown to typer as Shared's options
    after its own (``--reader`` unless ``reader`` is False, ``--levels`` when ``levels``)."""
    off = {"reader": not reader, "levels_file": not levels}
    fields = [f for f in dataclasses.fields(Shared) if not off.get(f.name)]
    hints = typing.get_type_hints(Shared, include_extras=True)
    added = [
        inspect.Parameter(
            f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=hints[f.name]
        )
        for f in fields
    ]

    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        own = inspect.signature(func, eval_str=True)
        params = [p for p in own.parameters.values() if p.name != "shared"]

        @functools.wraps(func)
        def run(**kwargs: Any) -> Any:
            shared = Shared(**{f.name: kwargs.pop(f.name, f.default) for f in fields})
            return func(**kwargs, shared=shared)

        run.__signature__ = own.replace(parameters=[*params, *added])
        run.__annotations__ = {p.name: p.annotation for p in [*params, *added]}
        return run

    return decorate


def open_data(data: Path, cfg):
    """The dataset at ``data`` with the reader, ontology, level table and T_BL of ``cfg``."""
    from terracld.data.factory import open_from_config
    from terracld.odometry.estimate import pose_estimator

    t_body_lidar = cfg.vehicle.body_to_lidar()
    return open_from_config(data, cfg.data, cfg.ground_truth, t_body_lidar, pose_estimator(cfg))


def require_folder(out: Path) -> None:
    """Stop with one line when ``out`` exists as something other than a folder."""
    from terracld.errors import InputError

    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")

"""``terracld benchmark``: every method on every simulated world, one table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import ConfigOption, QuietOption, SetOption


def benchmark(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")],
    worlds: Annotated[
        str, typer.Option("--worlds", help="Comma-separated: meadow, gobi, hills.")
    ] = "meadow,gobi,hills",
    methods: Annotated[
        str, typer.Option("--methods", help="Comma-separated: cld, rule, ordae, supervised.")
    ] = "cld,rule,ordae,supervised",
    seed: Annotated[int, typer.Option(help="Seed of the worlds, routes and scans.")] = 0,
    frames: Annotated[int | None, typer.Option(help="Scans a route (default 300).")] = None,
    columns: Annotated[int | None, typer.Option(help="LiDAR columns (default 1024).")] = None,
    val_frames: Annotated[
        str | None, typer.Option("--val-frames", help="Validation frames (default every 15th).")
    ] = None,
    test_frames: Annotated[
        str | None, typer.Option("--test-frames", help="Test frames (default every 3rd).")
    ] = None,
    quick: Annotated[
        bool,
        typer.Option("--quick", help="Smoke settings: tiny worlds and model, in about a minute."),
    ] = False,
    config: ConfigOption = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Simulate meadow, gobi and hills (training, validation and test routes), run ours, the
    rule-based and ORDAE-style baselines and the supervised upper bound on each world's test
    route with the oracle diagnostic; write OUT/benchmark.md and OUT/benchmark.json.

    Each world's data go to OUT/WORLD/data, each run to OUT/WORLD/METHOD (its own report.md);
    a finished run with the same settings is reused, so an interrupted benchmark resumes.
    """
    from dataclasses import replace

    from terracld.cli.common import setup_logging
    from terracld.cli.experiment import rich_progress
    from terracld.errors import ConfigError, InputError
    from terracld.experiment.benchmark import (
        METHODS,
        QUICK,
        WORLDS,
        BenchmarkSettings,
        run_benchmark,
    )

    setup_logging()
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    chosen_worlds = tuple(w.strip() for w in worlds.split(",") if w.strip())
    chosen_methods = tuple(m.strip() for m in methods.split(",") if m.strip())
    for kind, names, known in (
        ("world", chosen_worlds, WORLDS),
        ("method", chosen_methods, METHODS),
    ):
        bad = [n for n in names if n not in known]
        if bad or not names:
            raise ConfigError(f"--{kind}s: unknown {kind} {bad[:1]!r}; known: {', '.join(known)}")
    for name, value in (("--frames", frames), ("--columns", columns)):
        if value is not None and value < 1:
            raise ConfigError(f"{name} must be >= 1, got {value}")
    base = QUICK if quick else BenchmarkSettings()
    given = {
        "frames": frames,
        "columns": columns,
        "val_frames": val_frames,
        "test_frames": test_frames,
    }
    settings = replace(
        base,
        worlds=chosen_worlds,
        methods=chosen_methods,
        seed=seed,
        overrides=(*base.overrides, *(set_ or [])),
        **{k: v for k, v in given.items() if v is not None},
    )
    table = run_benchmark(
        out, settings, config, progress=rich_progress(quiet), quiet=quiet, echo=typer.echo
    )
    typer.echo(f"table: {out / 'benchmark.md'}  ({table['seconds']:.0f} s)")

"""``terracld classes``: each learned class of a trained model shown for a person to name, and
a levels file to edit and apply with ``--levels FILE``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import MODEL_HELP, OutOption, Shared, model_file, shared_options

DEFAULT_FRAMES = 10  # frames spread along the sequence without --frames


@shared_options()
def classes(
    model: Annotated[Path, typer.Argument(callback=model_file, help=MODEL_HELP)],
    data: Annotated[Path, typer.Option("--data", "-d", help="Dataset root (or one sequence).")],
    seq: Annotated[
        str | None,
        typer.Option(
            "--seq", "-s", help="Sequences: 00, 00-05 or 00,03 (default: the dataset's first)."
        ),
    ] = None,
    frames: Annotated[
        str | None,
        typer.Option(
            "--frames",
            "-f",
            help=f"Frames of each sequence: all, 0-49, 0:2000:40, 1,5,9 (default "
            f"{DEFAULT_FRAMES} spread along all of them).",
        ),
    ] = None,
    out: OutOption = Path("classes"),
    shared: Shared = Shared(),
) -> None:
    """Write OUT/levels.yaml (a level per class, to edit), OUT/classes.md and OUT/png/ (a
    picture per class) and print a table of the classes."""
    from rich.console import Console

    from terracld.cli.common import setup_logging
    from terracld.data.selection import parse_selection
    from terracld.errors import InputError
    from terracld.experiment.split import FrameKey, parse_sequences, role_name, spread_over
    from terracld.io import atomic_write_text
    from terracld.learning.inputs import frame_inputs, open_sequence
    from terracld.learning.model_settings import with_model_settings
    from terracld.learning.predictor import Predictor
    from terracld.levels.class_markdown import ClassesSource, classes_markdown, summary_table
    from terracld.levels.class_picture import draw_class_picture
    from terracld.levels.file import write_levels_file
    from terracld.levels.report import (
        PredictedFrame,
        class_rows,
        frame_counts,
        observed_cells,
        typical_cells,
    )

    setup_logging()
    cfg = with_model_settings(shared.resolve(), model)
    predictor = Predictor.load(model, cfg)
    names = parse_sequences(seq) if seq else (open_sequence(cfg, data, None).name,)
    sequences = [open_sequence(cfg, data, name) for name in names]
    if frames is None:
        every = [FrameKey(q.name, i) for q in sequences for i in sorted(q.indices)]
        keys = spread_over(every, DEFAULT_FRAMES)
    else:
        keys = [FrameKey(q.name, i) for q in sequences for i in parse_selection(frames, q.indices)]
    if not keys:
        raise InputError(data, "the sequence has no frame")
    console = Console(stderr=True, quiet=shared.quiet)
    predicted = []
    channels: tuple[str, ...] = ()
    for sequence in sequences:
        chosen = [k.index for k in keys if k.sequence == sequence.name]
        if not chosen:
            continue
        folder = out / "maps" if len(sequences) == 1 else out / "maps" / sequence.name
        with console.status(f"feature maps of {sequence.name}"):
            inputs = frame_inputs(cfg, sequence, chosen, None, folder, with_labels=False)
        predictor.check_channels(inputs.channels, inputs.source or folder)
        channels = inputs.channels
        with console.status(f"predicting {sequence.name}"):
            for frame, features, grid in zip(
                inputs.frames, inputs.features, inputs.grids, strict=True
            ):
                cls, _ = predictor.classes(features)
                yaw = _yaw(sequence, frame, cfg)
                predicted.append(PredictedFrame(frame, features, cls, grid, yaw))
    levels = predictor.levels
    lines = predictor.policy.lines
    statistics = predictor.record.class_statistics
    rows = class_rows(statistics, levels, lines)

    k = len(levels)
    counts = frame_counts(predicted, k)
    observed = observed_cells(predicted)

    levels_path = out / "levels.yaml"
    write_levels_file(levels_path, levels, rows, model=str(model))
    pictures = []
    with console.status("pictures"):
        for c in range(k):
            median = rows[c]["median_dz"]
            typical = typical_cells(predicted, c, median, channels)
            path = out / "png" / f"class_{c:02d}.png"
            draw_class_picture(path, c, levels[c], predicted, channels, typical)
            pictures.append(path)
    markdown = out / "classes.md"
    shown = (
        [k.index for k in keys] if len(names) == 1 else [f"{k.sequence}:{k.index}" for k in keys]
    )
    source = ClassesSource(str(model), str(data), role_name(names), shown, str(levels_path))
    text = classes_markdown(
        source,
        levels=levels,
        rows=rows,
        counts=counts,
        observed=observed,
        lines=lines,
        pictures=[p.relative_to(out).as_posix() for p in pictures],
    )
    atomic_write_text(markdown, text)

    for line in summary_table(levels, rows, counts, observed):
        typer.echo(line)
    typer.echo(f"wrote {levels_path}")
    typer.echo(f"wrote {markdown}")
    typer.echo(f"wrote {len(pictures)} pictures into {out / 'png'}")


def _yaw(sequence, frame: int, cfg) -> float | None:
    """rad, the vehicle's world heading at ``frame`` (None without poses)."""
    import numpy as np

    from terracld.picture import yaw_of

    if sequence.poses is None:
        return None
    pose = sequence.poses[frame]
    return yaw_of(pose @ np.linalg.inv(cfg.vehicle.body_to_lidar()))

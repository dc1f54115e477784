"""``terracld classes``: each learned class of a trained model shown for a person to name, and
a levels file to edit and apply with ``--levels FILE``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import OutOption, SeqOption, Shared, shared_options

DEFAULT_FRAMES = 10  # frames spread along the sequence without --frames


@shared_options()
def classes(
    model: Annotated[Path, typer.Argument(help="model.pt of a training run.")],
    data: Annotated[Path, typer.Option("--data", "-d", help="Dataset root (or one sequence).")],
    seq: SeqOption = None,
    frames: Annotated[
        str | None,
        typer.Option(
            "--frames",
            "-f",
            help=f"Frames: all, 0-49, 0:2000:40, 1,5,9 (default {DEFAULT_FRAMES} spread along "
            "the sequence).",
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
    from terracld.io import atomic_write_text
    from terracld.learning.inputs import frame_inputs, open_sequence, spread_key_frames
    from terracld.learning.model_settings import with_model_settings
    from terracld.learning.predictor import Predictor
    from terracld.levels.file import write_levels_file
    from terracld.levels.report import (
        PredictedFrame,
        class_rows,
        classes_markdown,
        draw_class_picture,
        frame_counts,
        observed_cells,
        summary_table,
        typical_cells,
    )

    setup_logging()
    cfg = with_model_settings(shared.resolve(), model)
    predictor = Predictor.load(model, cfg)
    sequence = open_sequence(cfg, data, seq)
    if frames is None:
        chosen = spread_key_frames(sequence.indices, DEFAULT_FRAMES)
    else:
        chosen = parse_selection(frames, sequence.indices)
    if not chosen:
        raise InputError(data, "the sequence has no frame")
    console = Console(stderr=True, quiet=shared.quiet)
    with console.status("feature maps"):
        inputs = frame_inputs(cfg, sequence, chosen, None, out / "maps", with_labels=False)
    predictor.check_channels(inputs.channels, inputs.source or out / "maps")
    levels = predictor.levels
    lines = predictor.policy.lines
    statistics = predictor.record.class_statistics
    rows = class_rows(statistics, levels, lines)

    predicted = []
    with console.status("predicting"):
        for frame, features, grid in zip(inputs.frames, inputs.features, inputs.grids, strict=True):
            cls, _ = predictor.classes(features)
            predicted.append(PredictedFrame(frame, features, cls, grid, _yaw(sequence, frame, cfg)))
    k = len(levels)
    counts = frame_counts(predicted, k)
    observed = observed_cells(predicted)

    levels_path = out / "levels.yaml"
    write_levels_file(levels_path, levels, rows, model=str(model))
    pictures = []
    with console.status("pictures"):
        for c in range(k):
            median = rows[c]["median_dz"]
            typical = typical_cells(predicted, c, median, inputs.channels)
            path = out / "png" / f"class_{c:02d}.png"
            draw_class_picture(path, c, levels[c], predicted, inputs.channels, typical)
            pictures.append(path)
    markdown = out / "classes.md"
    text = classes_markdown(
        model=str(model),
        data=str(data),
        sequence=sequence.name,
        frames=chosen,
        levels_path=str(levels_path),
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

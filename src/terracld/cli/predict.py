"""``terracld predict``: per-cell class, level and confidence maps of chosen frames."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import (
    ConfigOption,
    LevelsOption,
    QuietOption,
    ReaderOption,
    SetOption,
)


def predict(
    data: Annotated[Path, typer.Argument(help="Dataset root (or one sequence folder).")],
    model: Annotated[Path, typer.Option("--model", "-m", help="model.pt of a training run.")],
    seq: Annotated[str | None, typer.Option("--seq", "-s", help="Sequence.")] = None,
    frames: Annotated[
        str, typer.Option("--frames", "-f", help="Frames: all, 0-49, 0:2000:40, 1,5,9.")
    ] = "all",
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("pred"),
    maps: Annotated[
        Path | None, typer.Option("--maps", help="A build-maps folder holding F_t of the frames.")
    ] = None,
    png: Annotated[bool, typer.Option("--png/--no-png", help="PNGs like Fig. 9b.")] = True,
    reader: ReaderOption = None,
    levels_file: LevelsOption = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Write OUT/P_NNNNNN.npz (class, level, confidence, grid) and png/ for each frame."""
    import numpy as np
    from rich.console import Console
    from rich.progress import track

    from terracld.cli.common import resolve_config, setup_logging
    from terracld.config import write_resolved_config
    from terracld.data.selection import parse_selection
    from terracld.io import atomic_write_with
    from terracld.learning.checkpoint import load_model
    from terracld.learning.inputs import frame_inputs, open_sequence
    from terracld.learning.model_settings import with_model_settings
    from terracld.learning.prediction_pictures import (
        class_legend,
        colour_classes,
        colour_levels,
        write_png,
    )
    from terracld.learning.predictor import Predictor, prediction_arrays
    from terracld.levels.file import read_levels_file
    from terracld.picture import yaw_of

    setup_logging()
    cfg = resolve_config(config, set_, reader, levels_file)
    cfg = with_model_settings(cfg, model)
    core, meta = load_model(model)
    if levels_file is not None:
        read_levels_file(levels_file, len(meta["levels"]))  # the model's K, or one line
    predictor = Predictor(core, meta, cfg)
    sequence = open_sequence(cfg, data, seq)
    chosen = parse_selection(frames, sequence.indices)
    console = Console(stderr=True, quiet=quiet)
    with console.status("feature maps"):
        inputs = frame_inputs(cfg, sequence, chosen, maps, out / "maps", with_labels=False)
    predictor.check_channels(inputs.channels, maps or out / "maps")
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, out)
    levels = predictor.levels
    items = zip(inputs.frames, inputs.features, inputs.grids, strict=True)
    if not quiet:
        items = track(items, total=len(chosen), description="predicting", console=console)
    for frame, features, grid in items:
        cls, conf, level = predictor.predict(features)
        arrays = prediction_arrays(cls, conf, levels, grid, frame, level)
        atomic_write_with(
            out / f"P_{frame:06d}.npz", lambda t, a=arrays: np.savez_compressed(t, **a)
        )
        if png:
            pose = sequence.poses[frame] if sequence.poses is not None else np.eye(4)
            yaw = yaw_of(pose @ np.linalg.inv(cfg.vehicle.body_to_lidar()))
            where = {"cell_size": grid.cell_size, "yaw": yaw}
            write_png(
                out / "png" / f"level_{frame:06d}.png",
                colour_levels(arrays["level"]),
                title=f"frame {frame}: levels",
                **where,
            )
            write_png(
                out / "png" / f"class_{frame:06d}.png",
                colour_classes(cls),
                legend=class_legend(len(levels)),
                title=f"frame {frame}: classes",
                **where,
            )
    console.print(f"predicted {len(chosen)} frames into {out}; class -> level {levels}")

"""``terracld label``: the positive cells of a recorded drive (paper III-B), with pictures."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import DataArgument, FramesOption, OutOption, Shared, shared_options

FirstSeqOption = Annotated[
    str | None, typer.Option("--seq", "-s", help="Sequence to use; default the first one.")
]
PngEveryOption = Annotated[
    int,
    typer.Option(
        "--png-every",
        help="A picture (matplotlib, ~0.5 s) of every N-th selected frame; 0 (default): none.",
    ),
]
MapsOption = Annotated[
    Path | None,
    typer.Option(
        "--maps",
        help="A build-maps folder: label the grid of its F_t and draw its predicted elevation.",
    ),
]


def label_filename(frame: int) -> str:
    return f"G_{frame:06d}.npz"


@shared_options()
def label(
    data: DataArgument,
    out: OutOption,
    seq: FirstSeqOption = None,
    frames: FramesOption = "all",
    png_every: PngEveryOption = 0,
    maps: MapsOption = None,
    shared: Shared = Shared(),
) -> None:
    """Positive masks G_p (OUT/G_NNNNNN.npz) and Fig. 4-like pictures (OUT/png/G_NNNNNN.png).

    Each npz holds ``positive`` (n, n) bool, ``frame`` and the grid (``x0``, ``y0``,
    ``cell_size``, ``n``; terracld.labels.store).
    """
    import numpy as np
    from rich.console import Console
    from rich.progress import track

    from terracld.cli.common import open_data, setup_logging
    from terracld.config import write_resolved_config
    from terracld.data.selection import parse_selection
    from terracld.labels.frames import label_frames, label_kwargs
    from terracld.labels.positive_pictures import render_positive_overlay
    from terracld.labels.store import save_grid_map

    setup_logging()
    cfg = shared.resolve()
    dataset = open_data(data, cfg)
    name = seq or dataset.sequences()[0]
    sequence = dataset.sequence(name)
    sequence.require_poses()
    chosen = parse_selection(frames, sequence.indices)
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, out)
    results = label_frames(
        sequence,
        chosen,
        **label_kwargs(cfg),
        maps_dir=maps,
    )
    if not shared.quiet:
        results = track(results, total=len(chosen), description=f"labelling {name}", transient=True)
    counts = []
    for k, lf in enumerate(results):
        save_grid_map(out / label_filename(lf.index), lf.grid, positive=lf.positive, frame=lf.index)
        if png_every and k % png_every == 0:
            render_positive_overlay(
                out / "png" / f"G_{lf.index:06d}.png",
                lf.height,
                lf.positive,
                lf.grid,
                title=f"{name} frame {lf.index}: wheel tracks, frames t−{cfg.labels.past_frames}"
                f" … t+{cfg.labels.future_frames}",
                vehicle_xy=(float(lf.ground_xyz[0]), float(lf.ground_xyz[1])),
                background_label=lf.height_source,
                vehicle_yaw=lf.yaw,
            )
        counts.append(int(lf.positive.sum()))
    share = 100 * np.mean(counts) / cfg.grid.n_cells**2
    Console().print(
        f"labelled {len(counts)} frames of {name} into {out}: "
        f"{np.mean(counts):.0f} positive cells a frame ({share:.2f} % of the map)"
    )

"""``terracld ground-truth``: level maps from annotated scans (paper IV-B), with pictures."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from terracld.cli.common import ConfigOption, QuietOption, ReaderOption, SetOption
from terracld.cli.label import FramesOption, OutOption, PngEveryOption, SeqOption


def ground_truth(
    data: Annotated[Path, typer.Argument(help="Dataset root (or one sequence folder).")],
    out: OutOption,
    seq: SeqOption = None,
    frames: FramesOption = "all",
    png_every: PngEveryOption = 0,
    reader: ReaderOption = None,
    config: ConfigOption = None,
    set_: SetOption = None,
    quiet: QuietOption = False,
) -> None:
    """Ground-truth level maps (OUT/GT_NNNNNN.npz) and Fig. 9a-like pictures (OUT/png/).

    Each npz holds ``levels`` (n, n) uint8 (0 traversable, 1 risky, 2 non-traversable,
    255 unknown), ``frame`` and the grid (``x0``, ``y0``, ``cell_size``, ``n``).
    """
    import numpy as np
    from rich.console import Console
    from rich.progress import track
    from rich.table import Table

    from terracld.cli.common import resolve_config, setup_logging
    from terracld.config import write_resolved_config
    from terracld.data.factory import open_from_config
    from terracld.data.ontology import Level
    from terracld.data.selection import parse_selection
    from terracld.evaluation.gt_runner import ground_truth_frames
    from terracld.evaluation.level_pictures import render_levels
    from terracld.labels.store import save_grid_map

    setup_logging()
    cfg = resolve_config(config, set_, reader)
    dataset = open_from_config(data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    name = seq or dataset.sequences()[0]
    sequence = dataset.sequence(name)
    chosen = parse_selection(frames, sequence.indices)
    out.mkdir(parents=True, exist_ok=True)
    write_resolved_config(cfg, out)
    g = cfg.ground_truth
    results = ground_truth_frames(
        sequence,
        chosen,
        lut=dataset.ontology.point_level_lut(dataset.levels),
        t_body_lidar=cfg.vehicle.body_to_lidar(),
        cell_size=cfg.grid.cell_size,
        n_cells=cfg.grid.n_cells,
        past=g.past_frames,
        future=g.future_frames,
        stride=g.stride,
    )
    if not quiet:
        results = track(
            results, total=len(chosen), description=f"ground truth {name}", transient=True
        )
    totals = np.zeros(len(Level), np.int64)
    for k, gt in enumerate(results):
        save_grid_map(out / f"GT_{gt.index:06d}.npz", gt.grid, levels=gt.levels, frame=gt.index)
        if png_every and k % png_every == 0:
            render_levels(
                out / "png" / f"GT_{gt.index:06d}.png",
                gt.levels,
                gt.grid,
                title=f"{name} frame {gt.index}: ground truth of {len(gt.merged)} annotated scans",
                vehicle_xy=(float(gt.ground_xyz[0]), float(gt.ground_xyz[1])),
                vehicle_yaw=gt.yaw,
            )
        totals += [(gt.levels == lv).sum() for lv in Level]
    table = Table(title=f"ground truth of {len(chosen)} frames of {name} ({out})")
    table.add_column("level")
    table.add_column("cells", justify="right")
    table.add_column("share of the map", justify="right")
    table.add_column("share of known cells", justify="right")
    known = max(int(totals[:3].sum()), 1)
    for lv, count in zip(Level, totals, strict=True):
        of_known = f"{100 * count / known:.1f} %" if lv != Level.UNKNOWN else ""
        table.add_row(
            lv.name.lower(), str(count), f"{100 * count / max(totals.sum(), 1):.1f} %", of_known
        )
    Console().print(table)

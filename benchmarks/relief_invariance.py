"""Do the maps change with where on the slope the vehicle stands? (issue 12, the hills)

F_t carries heights relative to the vehicle's ground point, so the same patch of hillside reads
higher or lower as the vehicle drives down or up the slope. The encoder sees heights relative
to each patch's own ground (``model/token_input.py``), so the class of a world cell should not
depend on where the vehicle stood when it was mapped.

For pairs of frames ``gap`` apart along a route, the two maps are compared on the world cells
both classify (the grids share the global cell lattice): the share of those cells with the same
level, and with the same learned class, against the vehicle's height change between the two
frames. The maps also differ where the scans between the frames added observations, so read the
trend with |Δz|, and the models side by side. ``--png``: the two class maps (the cells both
frames share) of the pair with the largest |Δz|, a row per model.

    .venv/bin/python benchmarks/relief_invariance.py --data DATA --seq 00001
        --model RUN/model.pt [--model OTHER/model.pt] [--frames 0:300:5] [--gap 20]
        [--config DATA/world_config.yaml] [--png relief.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from terracld.config import load_config
from terracld.data.factory import open_from_config
from terracld.data.selection import parse_selection
from terracld.experiment.inputs import iter_frame_inputs
from terracld.learning.model_file import load_model
from terracld.learning.predictor import frame_levels, levels_of, predict_frame
from terracld.mapping.cost import valid_cells


def overlap(grid_a, grid_b) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
    """Index slices of the cells two lattice-aligned n × n grids share."""
    (ia, ja), (ib, jb) = grid_a.origin_index, grid_b.origin_index
    n = grid_a.n
    di, dj = ib - ia, jb - ja  # b's corner in a's cells
    sa = (slice(max(di, 0), n + min(di, 0)), slice(max(dj, 0), n + min(dj, 0)))
    sb = (slice(max(-di, 0), n + min(-di, 0)), slice(max(-dj, 0), n + min(-dj, 0)))
    return sa, sb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--seq", default="00001")
    ap.add_argument("--model", type=Path, action="append", required=True)
    ap.add_argument("--frames", default="0:300:5")
    ap.add_argument("--gap", type=int, default=20, help="frames between the two of a pair")
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--png", type=Path, default=None)
    args = ap.parse_args()

    config = args.config
    if config is None and (args.data / "world_config.yaml").exists():
        config = args.data / "world_config.yaml"
    cfg = load_config(config, [])
    data = open_from_config(args.data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    seq = data.sequence(args.seq)
    chosen = parse_selection(args.frames, seq.indices)
    frames = list(iter_frame_inputs(cfg, data, args.seq, chosen, None, False, False))
    z = {f.index: float(seq.poses[f.index][2, 3]) for f in frames}
    by_index = {f.index: f for f in frames}
    pairs = [(a, a + args.gap) for a in by_index if a + args.gap in by_index]

    maps: dict[str, dict[int, np.ndarray]] = {}
    classes: dict[str, dict[int, np.ndarray]] = {}
    for path in args.model:
        core, meta = load_model(path)
        levels = levels_of(meta, cfg)
        out, of_class = {}, {}
        for f in frames:
            cls, _ = predict_frame(core, meta, f.features, cfg, valid_cells(f.features, f.channels))
            out[f.index] = frame_levels(cls, levels, f.features, meta, cfg)
            of_class[f.index] = cls
        maps[str(path)], classes[str(path)] = out, of_class

    print(f"{len(pairs)} pairs {args.gap} frames apart on {args.data}:{args.seq}")
    dzs = np.array([z[b] - z[a] for a, b in pairs])
    bins = [(0.0, 0.5), (0.5, 1.5), (1.5, np.inf)]
    header = " | ".join(f"|dz| {lo:g}-{hi:g} m" for lo, hi in bins)
    print(f"model | same | {header} | all")
    for name in maps:
        for what, out in (("level", maps[name]), ("class", classes[name])):
            agree = []
            for a, b in pairs:
                sa, sb = overlap(by_index[a].grid, by_index[b].grid)
                la, lb = out[a][sa], out[b][sb]
                both = (la != 255) & (lb != 255)
                agree.append(float((la[both] == lb[both]).mean()) if both.any() else np.nan)
            agree = np.array(agree)
            cells = []
            for lo, hi in bins:
                sel = (np.abs(dzs) >= lo) & (np.abs(dzs) < hi)
                cells.append(f"{np.nanmean(agree[sel]):.3f} ({sel.sum()})" if sel.any() else "—")
            print(f"{name} | {what} | " + " | ".join(cells) + f" | {np.nanmean(agree):.3f}")
    if args.png is not None and pairs:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from terracld.learning.prediction_pictures import colour_classes

        a, b = pairs[int(np.argmax(np.abs(dzs)))]
        fig, axes = plt.subplots(len(maps), 2, figsize=(8, 4 * len(maps)), squeeze=False)
        for row, (name, out) in zip(axes, classes.items(), strict=True):
            sa, sb = overlap(by_index[a].grid, by_index[b].grid)
            for ax, (t, s) in zip(row, ((a, sa), (b, sb)), strict=True):
                ax.imshow(np.transpose(colour_classes(out[t][s]), (1, 0, 2)), origin="lower")
                run = Path(name).parent.parent.name
                ax.set_title(f"frame {t}, vehicle z {z[t]:+.2f} m\n{run}")
                ax.set_axis_off()
        fig.tight_layout()
        args.png.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.png, dpi=80)
        print(f"wrote {args.png} (frames {a} and {b}, dz {z[b] - z[a]:+.2f} m)")


if __name__ == "__main__":
    main()

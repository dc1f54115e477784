"""Simulated scans against the real RELLIS-3D frames, side by side.

    .venv/bin/python benchmarks/sim_realism.py [--frames 60] [--data SIM_DIR] [--seed 0]

Simulates the meadow default (64 × 2048, as the real frames) unless ``--data`` names an existing
simulated dataset, then prints, for the real frames and for the simulated ones (median over
frames), the statistics of the issue: valid points a scan, padding fraction, range percentiles,
each class's height above the ground and points per class, with the ratio sim / real.

The real frames hold ~16 800 returns from the vehicle itself (void, all within 2.5 m); the
simulator removes such returns by design (the issue asks for it), so the comparison uses the real
frames' scene returns (non-void); the raw figures are printed too. Heights above the ground use
one estimator for both: ground = median z of the valid returns of the 4 lowest beams.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from terracld.data.ontology import RELLIS3D

REAL = Path("/work/shared/data/rellis3d-examples/00000")
BEAMS = 64
HEIGHT_CLASSES = ("grass", "bush", "tree", "concrete")
SCORED_COUNTS = ("grass", "tree", "bush", "concrete", "fence", "puddle")  # >= 500 real points
COUNT_CLASSES = (
    "grass",
    "tree",
    "bush",
    "concrete",
    "fence",
    "puddle",
    "mud",
    "asphalt",
    "dirt",
    "log",
    "person",
)
PERCENTILES = (1, 10, 50, 90, 99)
ID = {name: cid for cid, name in RELLIS3D.items()}


def frame_stats(points: np.ndarray, labels: np.ndarray, scene_only: bool) -> dict[str, float]:
    """Statistics of one scan ``points: (R, 4)``, ``labels: (R,)`` (rows column-major)."""
    sem = labels & 0xFFFF
    valid = np.any(points[:, :3] != 0, axis=1)
    if scene_only:
        valid &= sem != ID["void"]
    stats: dict[str, float] = {
        "valid points": float(valid.sum()),
        "padding fraction": float(1 - valid.mean()),
    }
    r = np.linalg.norm(points[valid, :3], axis=1)
    for p, value in zip(PERCENTILES, np.percentile(r, PERCENTILES), strict=True):
        stats[f"range p{p} (m)"] = float(value)
    beam = np.arange(len(points)) % BEAMS
    low = valid & (beam >= BEAMS - 4)
    ground = float(np.median(points[low, 2])) if low.any() else np.nan
    stats["ground z (m)"] = ground
    for name in HEIGHT_CLASSES:
        m = valid & (sem == ID[name])
        stats[f"{name} height (m)"] = (
            float(np.median(points[m, 2]) - ground) if m.sum() > 20 else np.nan
        )
    for name in COUNT_CLASSES:
        stats[f"{name} points"] = float((valid & (sem == ID[name])).sum())
    return stats


def load(scan_dir: Path, label_dir: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for path in sorted(scan_dir.glob("*.bin")):
        points = np.fromfile(path, dtype=np.float32).reshape(-1, 4)  # (R, 4)
        labels = np.fromfile(label_dir / f"{path.stem}.label", dtype=np.uint32)
        out.append((points, labels))
    return out


def median_stats(frames: list[dict[str, float]]) -> dict[str, float]:
    """Median over frames; mean for the point counts (a rare class is absent from most)."""
    return {
        k: float((np.nanmean if k.endswith(" points") else np.nanmedian)([f[k] for f in frames]))
        for k in frames[0]
    }


def simulate(frames: int, seed: int, out: Path) -> Path:
    from terracld.sim.config import SimConfig
    from terracld.sim.simulate import simulate_dataset

    config = SimConfig(seed=seed, frames=frames, sequences=2)
    return simulate_dataset(config, out, progress=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", type=Path, default=None, help="an existing simulated dataset")
    args = parser.parse_args()

    real = load(REAL / "os1_cloud_node_kitti_bin", REAL / "os1_cloud_node_semantickitti_label_id")
    real_raw = median_stats([frame_stats(p, lab, scene_only=False) for p, lab in real])
    real_scene = median_stats([frame_stats(p, lab, scene_only=True) for p, lab in real])
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data or simulate(args.frames, args.seed, Path(tmp))
        sims, pooled = {}, []
        for seq in sorted(p for p in root.iterdir() if (p / "os1_cloud_node_kitti_bin").is_dir()):
            scans = load(
                seq / "os1_cloud_node_kitti_bin", seq / "os1_cloud_node_semantickitti_label_id"
            )
            per_frame = [frame_stats(p, lab, scene_only=False) for p, lab in scans]
            sims[seq.name] = median_stats(per_frame)
            pooled += per_frame
    all_sim = median_stats(pooled)
    print(
        f"real: {len(real)} frames of {REAL}; sim: {root} sequences {list(sims)} "
        f"(sim/real: all simulated frames pooled; median, mean for point counts)\n"
    )
    header = (
        f"{'statistic':22s} {'real raw':>10s} {'real scene':>11s} "
        + " ".join(f"{'sim ' + s:>11s}" for s in sims)
        + f" {'sim all':>10s} {'sim/real':>9s}  within 2x"
    )
    print(header)
    print("-" * len(header))
    failures = 0
    for key in real_scene:
        ref, sim = real_scene[key], all_sim[key]
        if (key.endswith("height (m)") and key.startswith("concrete")) or key == "ground z (m)":
            close = "yes" if abs(sim - ref) < 0.15 else "NO"
            verdict = f"{'Δ ' + format(sim - ref, '+.2f'):>9s}  {close}"
            judged = abs(sim - ref) < 0.15 if key != "ground z (m)" else True
        elif ref > 0 and np.isfinite(sim):
            ratio = sim / ref
            judged = 0.5 <= ratio <= 2.0
            verdict = f"{ratio:9.2f}  {'yes' if judged else 'NO'}"
        else:
            judged, verdict = True, f"{'-':>9s}  (no real value)"
        is_count = key.endswith(" points") and key.split()[0] in COUNT_CLASSES
        scored = not is_count or key.split()[0] in SCORED_COUNTS
        failures += (not judged) and scored
        cells = " ".join(f"{sims[s][key]:11.3g}" for s in sims)
        print(
            f"{key:22s} {real_raw[key]:10.3g} {ref:11.3g} {cells} {sim:10.3g} {verdict}"
            + ("" if scored else "  (info)")
        )
    print(f"\nscored statistics outside a factor of 2 (concrete height: |Δ| >= 0.15 m): {failures}")


if __name__ == "__main__":
    main()

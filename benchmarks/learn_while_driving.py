"""Learning while driving: the snapshots of ``terracld stream --learn`` against the offline model
trained on the same whole drive, both scored on another route of the same world.

1. Simulate the meadow world at the defaults: a training drive of ``--seconds`` s (10 Hz) and
   a second route of the same length, whose every ``--test-step``-th frame is scored (it
   chooses nothing).
2. Offline: ``terracld train`` on the whole training drive (defaults, no student).
3. Online: ``terracld stream --learn --realtime`` on the training drive, at its real rate.
4. Score, on the scored route: the rule-based baseline fitted on the offline run's key frames
   (the floor), the offline model, and every snapshot the learner published.

    .venv/bin/python benchmarks/learn_while_driving.py --work DIR [--seconds 300] [--set k=v]

Prints each snapshot's mIoU over the offline model's (targets after 30, 60, 120, 300 s: 0.80,
0.90, 0.95, 1.00), the loop's p95 over the LiDAR period (target ≤ 1.0) and the loop's and the
learner's peak memory; writes DIR/learn.json, DIR/learn.md and DIR/learn_curve.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

RATE = 10.0  # Hz, the simulated LiDAR's
MARKS_S = (30, 60, 120, 300)  # drive times of the targets
TARGETS = (0.80, 0.90, 0.95, 1.00)


def terracld(*args: str) -> float:
    """Run a terracld command; its wall time (s)."""
    tic = time.perf_counter()
    exe = Path(sys.executable).parent / "terracld"
    subprocess.run([str(exe), *args], check=True)
    return time.perf_counter() - tic


def score(data: Path, work: Path, test_step: int) -> dict[str, dict]:
    """PA / mIoU of the rule, the offline model and every snapshot on the scored route."""
    from terracld.baselines.rule import fit_rule
    from terracld.config import load_config
    from terracld.data.factory import open_from_config
    from terracld.evaluation.metrics import ConfusionMatrix
    from terracld.experiment.inputs import iter_frame_inputs
    from terracld.learning.model_file import load_model
    from terracld.learning.predictor import Predictor
    from terracld.mapping.cost import valid_cells
    from terracld.sim.worlds import world_config

    cfg = load_config(data / "world_config.yaml", [], base=world_config("meadow"))
    dataset = open_from_config(data, cfg.data, cfg.ground_truth, cfg.vehicle.body_to_lidar())
    offline = work / "offline" / "model.pt"
    _, record = load_model(offline)
    keys = list(record.key_frames)
    frames = list(iter_frame_inputs(cfg, dataset, "00000", keys, with_ground_truth=False))
    b = cfg.baselines
    rule = fit_rule(
        [f.features for f in frames], [f.positive for f in frames], frames[0].channels,
        risky_factor=b.rule_risky_factor,
    )  # fmt: skip
    del frames
    entries = json.loads((work / "learn" / "learn" / "snapshots.json").read_text())
    models = {"offline": offline}
    models |= {f"snapshot {e['snapshot']}": work / "learn" / "learn" / e["file"] for e in entries}
    predictors = {name: Predictor.load(path, cfg) for name, path in models.items()}
    confusion = {name: ConfusionMatrix() for name in ["rule", *predictors]}
    seq = dataset.sequence("00001")
    scored = list(seq.indices)[::test_step]
    for frame in iter_frame_inputs(cfg, dataset, "00001", scored, with_positive=False):
        known = valid_cells(frame.features, frame.channels)
        confusion["rule"].update(frame.levels, rule.predict(frame.features, frame.channels))
        for name, p in predictors.items():
            cls, _ = p.classes(frame.features, known)
            confusion[name].update(frame.levels, p.level_map(cls, frame.features))
    out = {name: c.scores().as_dict() | {"frames": len(scored)} for name, c in confusion.items()}
    for e in entries:
        out[f"snapshot {e['snapshot']}"]["entry"] = e
    return out


def curve(path: Path, scores: dict[str, dict], seconds: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    snaps = [v for k, v in scores.items() if k.startswith("snapshot")]
    x = [s["entry"]["drive_s"] for s in snaps]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(x, [s["miou"] for s in snaps], "o-", label="stream --learn snapshots")
    ax.axhline(scores["offline"]["miou"], color="k", ls="--", label="offline, whole drive")
    ax.axhline(scores["rule"]["miou"], color="grey", ls=":", label="rule-based (floor)")
    ax.set_xlabel("drive time at the snapshot (s)")
    ax.set_ylabel("mIoU, scored route")
    ax.set_xlim(0, seconds * 1.05)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="folder of the drive and runs")
    ap.add_argument("--seconds", type=float, default=300.0, help="length of the drive (s)")
    ap.add_argument("--test-step", type=int, default=30, help="score every N-th frame")
    ap.add_argument(
        "--set", dest="sets", action="append", default=[], help="a setting of train and stream"
    )
    a = ap.parse_args()
    sets = [arg for value in a.sets for arg in ("--set", value)]
    sets = ["--config", str(a.work / "data" / "world_config.yaml"), *sets]  # the world's table
    work = a.work
    data = work / "data"
    frames = int(a.seconds * RATE)
    times = {}
    if not (data / "00001").is_dir():
        times["simulate_s"] = terracld(
            "simulate", "--out", str(data), "--world", "meadow", "--frames", str(frames),
            "--sequences", "2", "-q",
        )  # fmt: skip
    if not (work / "offline" / "model.pt").is_file():
        times["train_s"] = terracld(
            "train", str(data), "--seq", "00000", "--out", str(work / "offline"),
            "--no-student", "-q", *sets,
        )  # fmt: skip
    if not (work / "learn" / "latency.json").is_file():
        times["stream_s"] = terracld(
            "stream", str(data), "--seq", "00000", "--learn", "--realtime",
            "--out", str(work / "learn"), "--png-every", "0", "-q", *sets,
        )  # fmt: skip
    scores = score(data, work, a.test_step)
    latency = json.loads((work / "learn" / "latency.json").read_text())
    base = scores["offline"]["miou"]
    lines = [
        f"drive {a.seconds:.0f} s ({frames} scans), scored on every {a.test_step}th frame of "
        f"route 00001 ({scores['offline']['frames']} frames)",
        f"offline (whole drive): mIoU {base:.4f}  PA {scores['offline']['pa']:.4f}",
        f"rule-based (floor):    mIoU {scores['rule']['miou']:.4f}  "
        f"PA {scores['rule']['pa']:.4f}  ({scores['rule']['miou'] / base:.3f} of offline)",
        "",
        "| snapshot | drive s | key frames held | rounds | mIoU | / offline |",
        "|---|---|---|---|---|---|",
    ]
    snaps = {k: v for k, v in scores.items() if k.startswith("snapshot")}
    for s in snaps.values():
        e = s["entry"]
        lines.append(
            f"| {e['snapshot']} | {e['drive_s']:.1f} | {e['key_frames_held']} | {e['rounds']} | "
            f"{s['miou']:.4f} | {s['miou'] / base:.3f} |"
        )
    lines.append("")
    for mark, target in zip(MARKS_S, TARGETS, strict=True):
        after = [s for s in snaps.values() if s["entry"]["drive_s"] >= mark - 1.0]
        if mark >= a.seconds:  # the last snapshot, at the drive's end
            after = list(snaps.values())[-1:]
        if after:
            s = after[0]
            lines.append(
                f"after {mark:3d} s: snapshot {s['entry']['snapshot']} "
                f"({s['entry']['drive_s']:.1f} s) mIoU / offline {s['miou'] / base:.3f} "
                f"(target {target:.2f})"
            )
    period = latency["lidar_period_ms"]
    total = latency["stages"]["total"]
    p95 = total["p95_ms"]
    lines += [
        "",
        f"loop p95 {p95:.1f} ms = {p95 / period:.2f} of the period (target ≤ 1.0), "
        f"median {total['median_ms']:.1f} ms, "
        f"{latency['frames']} frames, swaps {len(latency['learn']['swaps'])}, "
        f"messages dropped {latency['learn']['dropped_messages']}",
        f"times: {json.dumps({k: round(v) for k, v in times.items()})}",
    ]
    text = "\n".join(lines)
    print(text)
    curve(work / "learn_curve.png", scores, a.seconds)
    (work / "learn.md").write_text(text + "\n\n![](learn_curve.png)\n")
    (work / "learn.json").write_text(json.dumps({"scores": scores, "latency": latency}, indent=1))


if __name__ == "__main__":
    main()

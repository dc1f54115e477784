"""Learning while driving: the snapshots of ``terracld stream --learn`` against the offline model
of the same drive, after as many epochs as each snapshot's rounds and after its full training,
over several simulated worlds, all scored on another route of the same world.

For each ``--seeds`` value (the simulator's ``--seed``: world, routes, scans) in DIR/seed_S:

1. Simulate the meadow world: a training drive of ``--seconds`` s (10 Hz) and a second route
   of the same length, whose every ``--test-step``-th frame is scored (it chooses nothing).
2. Online: ``terracld stream --learn --realtime`` on the training drive, at its real rate.
3. Offline: ``terracld train``'s run on the whole training drive (defaults, no student), in
   this process, keeping the model after each snapshot's number of rounds as epochs: the
   same run and schedule stopped there, prototypes and level policy fitted as at the end
   (``benchmarks/learn_scores.py``).
4. Score on the scored route: the rule-based baseline fitted on the offline key frames (the
   floor), the offline models (teacher at ``patch.dense_stride``, as ``terracld predict``),
   and every snapshot as the loop classifies with it (its student where it has one, else its
   teacher tiled at the loop's stride). Per model: IoU of traversable / risky /
   non-traversable, PA, mIoU, its class → level table (``T``/``R``/``N`` a class) and the
   oracle mIoU of its classes (each class to the level most of its scored cells have:
   ``evaluation/oracle.py``; the learning apart from the level table, a diagnostic).

    .venv/bin/python benchmarks/learn_while_driving.py --work DIR [--seconds 300]
        [--seeds 0,1,2] [--marks 30,60,120,300] [--test-step 30] [--set k=v]

Prints a table per seed, then over the seeds (mean [min–max] ±std) at each mark: the
mIoU of the snapshot the loop mapped with once the mark's snapshot was out (where that one
was passed over for want of a student, the one before it) over the fully trained offline
model's (targets: ≥ 0.90 after 60 s, ≥ 0.97
after 300 s), over the offline model's at the same epochs, and the oracle mIoU of its classes
over the offline model's oracle mIoU; then the loop's p95 and maximum over the LiDAR period
(the learner runs through the whole drive; targets ≤ 1.0 and ≤ 1.5), frames not streamed and
messages to the learner dropped; per seed, the drive's ``OUT/learn/model.pt`` (as ``stream
--model`` classifies with it) against its last snapshot (target: within 0.02 mIoU). Writes
DIR/learn.json, DIR/learn.md, DIR/learn_curve.png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learn_scores import (
    SCORED_SEQ,
    as_the_loop,
    at_mark,
    end_of_drive,
    offline_inputs,
    ratio,
    score,
    spread,
    spread_text,
    teacher,
    train_offline,
)

RATE = 10.0  # Hz, the simulated LiDAR's
END = "end of drive"  # the drive's OUT/learn/model.pt (and student.pt)
END_GAP = 0.02  # mIoU: the end-of-drive model within this of the last snapshot's (a target)
TARGETS = {60: 0.90, 300: 0.97}  # mark (s) -> online / offline mIoU to reach
P95_MAX, PEAK_MAX = 1.0, 1.5  # loop latency over the LiDAR period: p95, maximum


def terracld(*args: str) -> float:
    """Run a terracld command; its wall time (s)."""
    tic = time.perf_counter()
    exe = Path(sys.executable).parent / "terracld"
    subprocess.run([str(exe), *args], check=True)
    return time.perf_counter() - tic


def run_seed(folder: Path, seed: int, seconds: float, test_step: int, sets: list[str]) -> dict:
    """Simulate, stream, train and score one world in ``folder`` (files kept are reused)."""
    from terracld.baselines.rule import fit_rule
    from terracld.config import load_config

    data, learn = folder / "data", folder / "learn"
    frames = int(seconds * RATE)
    times_file = folder / "times.json"
    times = json.loads(times_file.read_text()) if times_file.is_file() else {}
    if not (data / SCORED_SEQ).is_dir():
        times["simulate_s"] = terracld(
            "simulate", "--out", str(data), "--world", "meadow", "--seed", str(seed),
            "--frames", str(frames), "--sequences", "2", "-q",
        )  # fmt: skip
    config = ["--config", str(data / "world_config.yaml")]
    sets_args = [arg for value in sets for arg in ("--set", value)]
    if not (learn / "latency.json").is_file():
        times["stream_s"] = terracld(
            "stream", str(data), "--seq", "00000", "--learn", "--realtime", "--out", str(learn),
            "--png-every", "0", "-q", *config, *sets_args,
        )  # fmt: skip
    cfg = load_config(data / "world_config.yaml", sets)
    entries = json.loads((learn / "learn" / "snapshots.json").read_text())
    entries = [e for e in entries if e.get("file")]
    tic, trained = time.perf_counter(), not (folder / "offline" / "model.pt").is_file()
    inputs = offline_inputs(cfg, data, folder / "offline")
    offline = train_offline(
        cfg, inputs, folder / "offline", [cfg.learning.epochs, *(e["rounds"] for e in entries)]
    )
    if trained:
        times["offline_s"] = time.perf_counter() - tic
    b = cfg.baselines
    rule = fit_rule(
        inputs.features, inputs.positives, inputs.channels, risky_factor=b.rule_risky_factor
    )
    del inputs
    models = {f"offline @{r}": teacher(path, cfg) for r, path in sorted(offline.items())}
    models |= {f"snapshot {e['snapshot']}": as_the_loop(e, learn / "learn", cfg) for e in entries}
    models[END] = end_of_drive(learn / "learn", cfg)
    tic = time.perf_counter()
    scores = score(cfg, data, test_step, rule, models)
    times["score_s"] = time.perf_counter() - tic
    times_file.write_text(json.dumps(times))
    latency = json.loads((learn / "latency.json").read_text())
    return {
        "seed": seed,
        "frames": frames,
        "test_step": test_step,
        "epochs": cfg.learning.epochs,
        "entries": entries,
        "scores": scores,
        "latency": latency,
        "times": times,
    }


def snapshot_rows(run: dict) -> list[dict]:
    """Per snapshot: its entry, scores, its ratios to the offline models and whether the loop
    used it (a snapshot without a student is passed over once the loop has one)."""
    s, full = run["scores"], f"offline @{run['epochs']}"
    learn = run["latency"].get("learn") or {}
    passed = {p["snapshot"] for p in learn.get("passed_over_snapshots", [])}
    rows = []
    for e in run["entries"]:
        snap = s[f"snapshot {e['snapshot']}"]
        same = s[f"offline @{min(e['rounds'], run['epochs'])}"]
        rows.append({
            "entry": e, "score": snap, "same_rounds": same,
            "to_offline": ratio(snap["miou"], s[full]["miou"]),
            "to_same_rounds": ratio(snap["miou"], same["miou"]),
            "oracle_to_offline": ratio(snap["oracle_miou"], s[full]["oracle_miou"]),
            "used": e["snapshot"] not in passed,
        })  # fmt: skip
    return rows


def loop_figures(run: dict) -> dict:
    """The loop's latency over the LiDAR period, frames not streamed, messages dropped."""
    lat = run["latency"]
    period, total = lat["lidar_period_ms"], lat["stages"]["total"]
    learn = lat.get("learn") or {}
    return {
        "p95": total["p95_ms"] / period,
        "max": total["max_ms"] / period,
        "median_ms": total["median_ms"],
        "frames_over_period": lat["frames_over_period"],
        "frames_not_streamed": run["frames"] - lat["frames"],
        "dropped_messages": learn.get("dropped_messages"),
        "swaps": len(learn.get("swaps", [])),
        "loop_rss_mb": learn.get("loop_rss_mb"),
        "learner_rss_mb": max((e.get("rss_mb") or 0 for e in run["entries"]), default=None),
    }


def f3(x: float) -> str:
    return "–" if x != x else f"{x:.3f}"


def seed_table(run: dict) -> list[str]:
    s, full = run["scores"], f"offline @{run['epochs']}"
    base = s[full]
    lines = [
        f"### seed {run['seed']}: drive {run['frames'] / RATE:.0f} s ({run['frames']} scans), "
        f"scored on every {run['test_step']}th frame of route 00001 ({base['frames']} frames)",
        "",
        "| model | drive s | held | rounds | scored by | IoU T / R / N | PA | mIoU | ÷ offline "
        "| offline same rounds mIoU | ÷ it | oracle mIoU | ÷ offline oracle | class → level |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in snapshot_rows(run):
        e, m = r["entry"], r["score"]
        lines.append(
            f"| snapshot {e['snapshot']} | {e['drive_s']:.1f} | {e['key_frames_held']} | "
            f"{e['rounds']} | {m['by']}{'' if r['used'] else ', passed over'} | "
            f"{f3(m['traversable'])} / {f3(m['risky'])} / "
            f"{f3(m['non_traversable'])} | {f3(m['pa'])} | {f3(m['miou'])} | "
            f"{f3(r['to_offline'])} | {f3(r['same_rounds']['miou'])} | {f3(r['to_same_rounds'])} "
            f"| {f3(m['oracle_miou'])} | {f3(r['oracle_to_offline'])} | `{m['levels']}` |"
        )
    for name in [k for k in s if k.startswith("offline")] + [k for k in s if k == END] + ["rule"]:
        m = s[name]
        what = {END: "end of drive: OUT/learn/model.pt", "rule": "rule-based (floor)"}.get(
            name, f"{name} epochs"
        )
        oracle = ("–", "–")
        if "oracle_miou" in m:
            oracle = (f3(m["oracle_miou"]), f3(ratio(m["oracle_miou"], base["oracle_miou"])))
        lines.append(
            f"| {what} | | | | {m.get('by', 'rule')} | {f3(m['traversable'])} / "
            f"{f3(m['risky'])} / {f3(m['non_traversable'])} | {f3(m['pa'])} | {f3(m['miou'])} | "
            f"{f3(ratio(m['miou'], base['miou']))} | | | {oracle[0]} | {oracle[1]} | "
            f"`{m.get('levels', '')}` |"
        )
    loop = loop_figures(run)
    rows = snapshot_rows(run)
    if END in s and rows:
        gap = s[END]["miou"] - rows[-1]["score"]["miou"]
        lines += [
            "",
            f"end of drive − last snapshot: mIoU {gap:+.4f} (target within ±{END_GAP})",
        ]
    lines += [
        "",
        f"loop: p95 {loop['p95']:.2f}, max {loop['max']:.2f} of the period (targets ≤ "
        f"{P95_MAX}, ≤ {PEAK_MAX}), median {loop['median_ms']:.1f} ms, "
        f"{loop['frames_over_period']} frames over the period, {loop['frames_not_streamed']} "
        f"frames not streamed, {loop['dropped_messages']} messages dropped, {loop['swaps']} "
        f"swaps; loop {loop['loop_rss_mb']} MB, learner ≤ {loop['learner_rss_mb']} MB",
        f"times: {json.dumps({k: round(v) for k, v in run['times'].items()})}",
    ]
    return lines


def summary(runs: list[dict], marks: list[float], seconds: float) -> tuple[list[str], dict]:
    """The table over seeds at each mark, the loop's figures over seeds, and the same as data."""
    lines = [
        f"### over {len(runs)} seed(s) ({', '.join(str(r['seed']) for r in runs)}): "
        "mean [min–max] ±std",
        "",
        "| mark s | snapshots | ÷ offline (target) | ÷ offline same rounds "
        "| oracle ÷ offline oracle |",
        "|---|---|---|---|---|",
    ]
    data: dict = {"marks": {}}
    for mark in marks:
        picked = []
        for run in runs:
            rows = snapshot_rows(run)
            i = at_mark([r["entry"]["drive_s"] for r in rows], mark, seconds)
            if i is not None:  # what the loop mapped with then: the last it did not pass over
                i = next((j for j in range(i, -1, -1) if rows[j]["used"]), i)
                picked.append((run["seed"], rows[i]))
        stats = {key: spread([r[key] for _, r in picked])
                 for key in ("to_offline", "to_same_rounds", "oracle_to_offline")}  # fmt: skip
        target = TARGETS.get(int(mark))
        data["marks"][str(mark)] = stats | {
            "target": target,
            "snapshots": {str(seed): r["entry"]["snapshot"] for seed, r in picked},
        }
        names = ", ".join(
            f"{seed}:{r['entry']['snapshot']} ({r['entry']['drive_s']:.0f} s, {r['score']['by']})"
            for seed, r in picked
        )
        lines.append(
            f"| {mark:g} | {names or '–'} | {spread_text(stats['to_offline'])}"
            f"{f' (≥ {target:.2f})' if target else ''} | {spread_text(stats['to_same_rounds'])} | "
            f"{spread_text(stats['oracle_to_offline'])} |"
        )
    loops = [loop_figures(r) for r in runs]
    data["loop"] = {k: spread([lp[k] for lp in loops]) for k in ("p95", "max")}
    data["loop"] |= {
        k: sum(lp[k] or 0 for lp in loops)
        for k in ("frames_not_streamed", "dropped_messages", "frames_over_period")
    }
    lines += [
        "",
        f"loop over the period: p95 {spread_text(data['loop']['p95'])} (target ≤ {P95_MAX}), "
        f"max {spread_text(data['loop']['max'])} (target ≤ {PEAK_MAX}); over all seeds "
        f"{data['loop']['frames_not_streamed']} frames not streamed, "
        f"{data['loop']['dropped_messages']} messages to the learner dropped",
    ]
    return lines, data


def curve(path: Path, runs: list[dict], seconds: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for n, run in enumerate(runs):
        rows = snapshot_rows(run)
        x = [r["entry"]["drive_s"] for r in rows]
        color = f"C{n}"
        ax.plot(x, [r["to_offline"] for r in rows], "o-", color=color,
                label=f"seed {run['seed']}: mIoU ÷ offline")  # fmt: skip
        ax.plot(x, [r["oracle_to_offline"] for r in rows], "x:", color=color,
                label=f"seed {run['seed']}: oracle ÷ offline oracle")  # fmt: skip
    for mark, target in TARGETS.items():
        ax.plot([mark], [target], "k_", ms=14)
    ax.axhline(1.0, color="k", ls="--", lw=0.8)
    ax.set_xlabel("drive time at the snapshot (s)")
    ax.set_ylabel("snapshot ÷ offline (whole drive)")
    ax.set_xlim(0, seconds * 1.05)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="folder of the drives and runs")
    ap.add_argument("--seconds", type=float, default=300.0, help="length of the drive (s)")
    ap.add_argument("--seeds", default="0,1,2", help="simulator seeds, one world each")
    ap.add_argument("--marks", default="30,60,120,300", help="drive times summarised (s)")
    ap.add_argument("--test-step", type=int, default=30, help="score every N-th frame")
    ap.add_argument(
        "--set", dest="sets", action="append", default=[], help="a setting of train and stream"
    )
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    marks = [float(m) for m in a.marks.split(",")]
    runs = []
    for seed in seeds:
        runs.append(run_seed(a.work / f"seed_{seed}", seed, a.seconds, a.test_step, a.sets))
        print("\n".join(seed_table(runs[-1])) + "\n", flush=True)
    lines, data = summary(runs, marks, a.seconds)
    command = " ".join(["benchmarks/learn_while_driving.py", *sys.argv[1:]])
    text = "\n\n".join(["\n".join(seed_table(r)) for r in runs] + ["\n".join(lines)])
    print("\n".join(lines))
    curve(a.work / "learn_curve.png", runs, a.seconds)
    (a.work / "learn.md").write_text(f"`{command}`\n\n{text}\n\n![](learn_curve.png)\n")
    out = {"command": command, "summary": data, "seeds": runs}
    (a.work / "learn.json").write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()

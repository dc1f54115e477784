"""``terracld benchmark --real DATA``: the whole method on real labelled drives.

One experiment over a SemanticKITTI-layout recording (``experiment/protocol.py``): every
method fitted on the training sequences, what it chooses chosen on the validation sequences,
scored on the test sequences, one confusion matrix per method over all test frames and one per
test sequence. Beside them, a model trained elsewhere (``terracld demo``'s, on the simulated
meadow) applied unchanged to every test scan (``experiment/real_check.py``): the sim-to-real
row. The table (``OUT/real_benchmark.md`` / ``.json`` and a section of the experiment's report)
gives PA, mIoU, per-level IoU and coverage per method, in total and per test sequence, and the
ratios the targets are stated in.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from terracld.config import TerraConfig
from terracld.evaluation.metrics import ConfusionMatrix
from terracld.experiment.markdown import number
from terracld.experiment.progress import Progress, no_progress
from terracld.experiment.split import Split, role_name
from terracld.io import atomic_write_text

TRAIN, VAL, TEST = "00-05", "06-07", "08-10"  # SemanticKITTI's labelled sequences by role
METHODS = ("cld", "rule", "ordae", "supervised")
SIM_TO_REAL = "sim_to_real"  # the row of the model trained on a simulated world
HEADING = "## Real drives: the benchmark"


@dataclass(frozen=True)
class RealBenchmark:
    """The rows of the table: method -> its scores (``protocol.scores_json`` fields, with
    ``per_sequence``; ``oracle_miou`` for a method with classes)."""

    split: Split
    rows: dict[str, dict[str, Any]]
    data: Path
    sim_model: Path | None

    def ratios(self) -> dict[str, float]:
        """The figures the targets are stated in, where both rows exist."""
        r = self.rows
        out: dict[str, float] = {}
        if "cld" in r and "rule" in r:
            out["miou_ours_minus_rule"] = r["cld"]["miou"] - r["rule"]["miou"]
        if "cld" in r and "supervised" in r:
            out["miou_ours_over_bound"] = r["cld"]["miou"] / r["supervised"]["miou"]
            out["pa_ours_over_bound"] = r["cld"]["pa"] / r["supervised"]["pa"]
        if "cld" in r and r["cld"].get("oracle_miou") is not None:
            out["miou_oracle_minus_ours"] = r["cld"]["oracle_miou"] - r["cld"]["miou"]
        return out


def run_real_benchmark(
    config: TerraConfig,
    data: Path,
    split: Split,
    methods: list[str],
    out: Path,
    sim_model: Path | None = None,
    progress: Progress = no_progress,
    echo: Callable[[str], None] = print,
) -> RealBenchmark:
    """The experiment of ``methods`` on ``split`` into ``OUT/experiment``, the sim-to-real row
    of ``sim_model`` (when given), and the table into ``OUT``."""
    from terracld.experiment.pipeline import run_experiment_command
    from terracld.experiment.report import add_section

    experiment = out / "experiment"
    metrics = run_experiment_command(
        config,
        data,
        split,
        methods,
        experiment,
        progress=progress,
        tsne=False,
        title=f"terracld real benchmark: {data.name}",
    )
    rows = {name: _row_of(name, m) for name, m in metrics.items()}
    if sim_model is not None:
        rows[SIM_TO_REAL] = sim_to_real(config, data, split, sim_model, experiment, progress)
    else:
        echo(f"{SIM_TO_REAL}: skipped (--sim-model RUN/model.pt names a model to apply)")
    bench = RealBenchmark(split, rows, data, sim_model)
    atomic_write_text(
        out / "real_benchmark.json", json.dumps(benchmark_json(bench), indent=2) + "\n"
    )
    lines = benchmark_section(bench)
    atomic_write_text(out / "real_benchmark.md", "\n".join(lines) + "\n")
    add_section(experiment / "report.md", lines)
    return bench


def _row_of(name: str, metrics: dict[str, Any]) -> dict[str, Any]:
    """A method's row; the oracle of its partition for a method with learned classes."""
    from terracld.experiment.report import BASELINES

    keys = ("pa", "miou", "iou", "coverage", "frames", "per_sequence")
    row = {k: metrics[k] for k in keys}
    oracle = metrics.get("oracle", {})
    row["oracle_miou"] = None if name in BASELINES else oracle.get("oracle_miou")
    return row


def sim_to_real(
    config: TerraConfig,
    data: Path,
    split: Split,
    model: Path,
    experiment: Path,
    progress: Progress,
) -> dict[str, Any]:
    """The model at ``model`` applied unchanged to every scan of the test sequences."""
    from terracld.experiment.real_check import run_real_check
    from terracld.experiment.scores import scores_json

    total = ConfusionMatrix()
    per_sequence: dict[str, Any] = {}
    pictures = []
    frames = 0
    for name in split.test:
        check = run_real_check(model, data, experiment, config, name, progress)
        total = total + check.confusion
        per_sequence[name] = scores_json(check.confusion, len(check.frames))
        pictures.append(check.picture)
        frames += len(check.frames)
    return {
        **scores_json(total, frames),
        "per_sequence": per_sequence,
        "oracle_miou": None,
        "pictures": pictures,
    }


def benchmark_json(bench: RealBenchmark) -> dict[str, Any]:
    return {
        "data": str(bench.data),
        "sequences": {role: list(names) for role, names in bench.split.roles().items()},
        "sim_model": None if bench.sim_model is None else str(bench.sim_model),
        "rows": bench.rows,
        "ratios": bench.ratios(),
    }


SIM_TO_REAL_NAME = "Ours, trained on the simulated meadow (sim-to-real)"


def row_name(name: str) -> str:
    """The name of a row of the table."""
    from terracld.experiment.methods import display_name

    return SIM_TO_REAL_NAME if name == SIM_TO_REAL else display_name(name)


def benchmark_section(bench: RealBenchmark) -> list[str]:
    """The Markdown of the table, its heading first."""
    roles = {role: role_name(names) for role, names in bench.split.roles().items()}
    tests = list(bench.split.test)
    lines = [
        HEADING,
        "",
        f"Real labelled drives `{bench.data}`: trained on {roles['training']}, "
        + (f"chosen on {roles['validation']}, " if "validation" in roles else "")
        + f"scored on {roles['test']} (nothing chosen there). Total over all test frames; "
        "mIoU per test sequence after it.",
        "",
        "| method | PA | mIoU | IoU trav. | IoU risky | IoU non-trav. | coverage | oracle mIoU | "
        + " | ".join(f"mIoU {t}" for t in tests)
        + " |",
        "|---" * (8 + len(tests)) + "|",
    ]
    for name, r in bench.rows.items():
        iou = r["iou"]
        cells = [
            row_name(name),
            number(r["pa"]),
            number(r["miou"]),
            number(iou["traversable"]),
            number(iou["risky"]),
            number(iou["non_traversable"]),
            number(r["coverage"]),
            number(r.get("oracle_miou")),
            *(number(r["per_sequence"].get(t, {}).get("miou")) for t in tests),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    for picture in bench.rows.get(SIM_TO_REAL, {}).get("pictures", []):
        lines += [
            "",
            f"![the sim-to-real model on a test scan, beside its ground truth]({picture})",
        ]
    ratios = bench.ratios()
    if ratios:
        lines += ["", "| ratio | value |", "|---|---|"]
        lines += [f"| {k} | {v:.4f} |" for k, v in ratios.items()]
    return [*lines, ""]

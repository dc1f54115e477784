"""The summary arithmetic of ``benchmarks/learn_while_driving.py`` (``benchmarks/learn_scores.py``):
known answers for the spread over seeds, the ratios, the snapshot at a mark and the level table."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from learn_scores import at_mark, ratio, spread, spread_text, table_letters


def test_spread_of_three_values() -> None:
    s = spread([0.9, 1.0, 1.1])
    assert s["n"] == 3
    assert s["mean"] == pytest.approx(1.0)
    assert (s["min"], s["max"]) == (0.9, 1.1)
    assert s["std"] == pytest.approx(math.sqrt(0.02 / 3))
    assert spread_text(s) == "1.000 [0.900–1.100] ±0.082 (n=3)"


def test_spread_leaves_out_what_is_not_finite() -> None:
    assert spread([0.5, math.nan, math.inf])["n"] == 1
    assert spread([0.5, math.nan])["mean"] == 0.5
    empty = spread([math.nan])
    assert empty["n"] == 0 and math.isnan(empty["mean"])
    assert spread_text(empty) == "–"


def test_ratio_is_nan_without_a_denominator() -> None:
    assert ratio(0.45, 0.5) == pytest.approx(0.9)
    assert math.isnan(ratio(0.45, 0.0))
    assert math.isnan(ratio(math.nan, 0.5))


def test_the_snapshot_at_a_mark() -> None:
    drive_s = [30.4, 61.0, 92.0, 299.9]
    assert at_mark(drive_s, 30, 300) == 0
    assert at_mark(drive_s, 60, 300) == 1  # 59 s and later count
    assert at_mark(drive_s, 120, 300) == 3
    assert at_mark(drive_s, 300, 300) == 3  # the drive's end: the last
    assert at_mark([30.0], 60, 300) is None
    assert at_mark([], 300, 300) is None


def test_table_letters() -> None:
    assert table_letters([0, 0, 1, 2, 255]) == "TTRN?"


def test_a_snapshot_the_loop_passed_over_is_not_the_one_at_its_mark() -> None:
    from learn_while_driving import snapshot_rows, summary

    def scored(miou: float) -> dict:
        return {"miou": miou, "oracle_miou": miou, "by": "student"}

    marks = ((0, 30.0), (1, 70.0), (2, 299.0))
    entries = [{"snapshot": n, "drive_s": t, "rounds": 10} for n, t in marks]
    run = {
        "seed": 0,
        "epochs": 50,
        "entries": entries,
        "frames": 3000,
        "scores": {
            "offline @50": scored(0.5),
            "offline @10": scored(0.4),
            "snapshot 0": scored(0.45),
            "snapshot 1": scored(0.3),
            "snapshot 2": scored(0.5),
        },
        "latency": {
            "lidar_period_ms": 100.0,
            "frames": 3000,
            "frames_over_period": 0,
            "stages": {"total": {"p95_ms": 80.0, "max_ms": 120.0, "median_ms": 50.0}},
            "learn": {"passed_over_snapshots": [{"snapshot": 1}], "swaps": []},
        },
    }
    assert [r["used"] for r in snapshot_rows(run)] == [True, False, True]
    _, data = summary([run], [60.0, 300.0], 300.0)
    assert data["marks"]["60.0"]["snapshots"] == {"0": 0}  # snapshot 1 was passed over
    assert data["marks"]["60.0"]["to_offline"]["mean"] == pytest.approx(0.9)
    assert data["marks"]["300.0"]["snapshots"] == {"0": 2}

"""``terracld benchmark --quick`` on a tiny world: the table, the oracle beside, resuming."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from terracld.experiment.benchmark import QUICK, finished_run, run_key, world_settings


def terracld(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "terracld", *map(str, args)], capture_output=True, text=True
    )


def test_quick_benchmark_writes_the_table_and_resumes(tmp_path: Path):
    out = tmp_path / "bench"
    args = ["benchmark", "--quick", "--worlds", "hills", "--out", out, "-q"]
    first = terracld(*args, "--methods", "rule,cld")
    assert first.returncode == 0, first.stderr
    table = json.loads((out / "benchmark.json").read_text())
    assert list(table["worlds"]) == ["hills"]
    for method in ("rule", "cld"):
        m = table["worlds"]["hills"]["methods"][method]
        assert m["sequences"] == {"training": "00000", "validation": "00001", "test": "00002"}
        assert 0 <= m["miou"] <= 1 and 0 <= m["validation"]["miou"] <= 1
        assert m["oracle"]["uses_ground_truth"] is True
        assert (out / "hills" / method / "report.md").is_file()
    # The hills' own table scores dirt as traversable.
    saved = (out / "hills" / "cld" / "config.yaml").read_text()
    assert "- dirt" in saved
    text = (out / "benchmark.md").read_text()
    assert "| hills | Ours (CLD) |" in text and "oracle mIoU (uses GT)" in text
    assert "per learned class" in text
    # Run again: the world and both finished runs are reused, the table is written again.
    (out / "benchmark.md").unlink()
    again = terracld(*args, "--methods", "cld,rule")
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("reusing the finished run") == 2
    assert "hills: reused" in again.stdout
    table = json.loads((out / "benchmark.json").read_text())
    assert list(table["worlds"]["hills"]["methods"]) == ["cld", "rule"]
    assert (out / "benchmark.md").is_file()
    # Another setting is another run.
    config = world_settings("hills", QUICK, None)
    data = out / "hills" / "data"
    assert finished_run(out / "hills" / "rule", run_key(config, data, QUICK, "rule"))
    other = world_settings("hills", QUICK.__class__(**{**QUICK.__dict__, "overrides": ()}), None)
    assert finished_run(out / "hills" / "rule", run_key(other, data, QUICK, "rule")) is None


def test_benchmark_rejects_unknown_worlds_and_methods(tmp_path: Path):
    for bad in (["--worlds", "desert"], ["--methods", "magic"]):
        result = terracld("benchmark", "--quick", "--out", tmp_path / "b", *bad)
        assert result.returncode == 2 and "terracld: error:" in result.stderr
        assert "Traceback" not in result.stderr

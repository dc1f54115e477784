"""Command-line paths run as the console script runs them: ``config`` and ``ablation`` on a tiny
world."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import yaml

from conftest import run_terracld
from terracld.config import config_to_yaml, load_config


def terracld(*args: str | Path) -> subprocess.CompletedProcess:
    return run_terracld(*args)


def test_config_prints_writes_and_reads_back(tmp_path: Path):
    shown = terracld("config", "--set", "learning.k=6", "--set", "grid.size=30")
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout == config_to_yaml(load_config(overrides=["learning.k=6", "grid.size=30"]))
    tree = yaml.safe_load(shown.stdout)
    assert tree["learning"]["k"] == 6 and tree["grid"]["size"] == 30.0
    assert tree["patch"]["m"] == 11  # the rest are the defaults

    out = tmp_path / "sub" / "c.yaml"  # parents are made
    written = terracld("config", "--set", "learning.k=6", "--out", out)
    assert written.returncode == 0 and written.stdout == ""
    again = terracld("config", "--config", out)  # the file reads back to the same configuration
    assert again.returncode == 0 and again.stdout == out.read_text()
    assert yaml.safe_load(again.stdout)["learning"]["k"] == 6
    assert not [p.name for p in out.parent.iterdir() if p.name != "c.yaml"]  # no temporary file


def test_config_refuses_an_unknown_key():
    result = terracld("config", "--set", "learning.kk=6")
    assert result.returncode == 2 and "learning.kk: unknown key" in result.stderr
    assert "Traceback" not in result.stderr


def test_ablation_on_a_tiny_world(tiny_world: Path, tmp_path: Path):
    from test_experiment import TINY as EXPERIMENT_TINY

    sets = [a for s in EXPERIMENT_TINY for a in ("--set", s)]
    out = tmp_path / "ablation"
    args = ["ablation", "--data", tiny_world, "--train-seq", "00000", "--test-seq", "00001"]
    picks = ["--groups", "loss", "--test-frames", "0:16:8"]
    result = terracld(*args, "--out", out, *picks, *sets, "-q")
    assert result.returncode == 0, result.stderr
    table = json.loads((out / "ablation.json").read_text())
    assert set(table) == {"loss"}
    assert set(table["loss"]) == {"cont", "cls", "sum"}
    for m in table["loss"].values():
        assert 0.0 <= m["pa"] <= 1.0 and 0.0 <= m["miou"] <= 1.0
    assert (out / "report.md").read_text().count("\n") > 5
    for name in ("cont", "cls", "sum"):
        assert (out / "runs").is_dir() and name in result.stdout
    assert not list(out.rglob("INCOMPLETE")) and not list(out.rglob(".~*"))
    bad = terracld(*args, "--out", tmp_path / "b", "--groups", "lossy", *sets, "-q")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr

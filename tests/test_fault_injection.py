"""Fault injection: ``build-maps`` and ``train`` killed (SIGKILL) at random points, then run
again, end with the very outputs of an uninterrupted run and no stray file.

A rerun of ``train`` passes ``--resume`` when the killed run left a checkpoint, as a user would.
One kill point per command runs by default; more seeds are marked slow.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from test_learning_cli import TINY, write_sequence

RUN = [sys.executable, "-m", "terracld"]
SETS = [a for s in TINY for a in ("--set", s)]
SLOW_SEEDS = [pytest.param(s, marks=pytest.mark.slow) for s in range(1, 6)]


def _args(command: str, data: Path) -> list[str]:
    common = [command, str(data), "--seq", "00000", *SETS, "-q"]
    if command == "build-maps":
        return [*common, "--no-png"]
    return [*common, "--epochs", "3"]


def _run(args: list[str], out: Path) -> float:
    tic = time.monotonic()
    done = subprocess.run([*RUN, *args, "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return time.monotonic() - tic


def _killed(args: list[str], out: Path, after: float) -> None:
    process = subprocess.Popen(
        [*RUN, *args, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        process.wait(timeout=after)
    except subprocess.TimeoutExpired:
        os.kill(process.pid, signal.SIGKILL)
        process.wait()


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def _same_maps(a: Path, b: Path) -> None:
    for path in sorted(a.glob("F_*.npz")):
        with np.load(path) as x, np.load(b / path.name) as y:
            assert x.files == y.files
            for key in x.files:
                np.testing.assert_array_equal(x[key], y[key], err_msg=f"{path.name}:{key}")


def _same_model(a: Path, b: Path) -> None:
    x = torch.load(a / "model.pt", weights_only=False)
    y = torch.load(b / "model.pt", weights_only=False)
    for key, value in x["state_dict"].items():
        assert torch.equal(value, y["state_dict"][key]), key
    assert x["levels"] == y["levels"] and x["key_frames"] == y["key_frames"]
    assert [r["loss"] for r in x["log"]] == [r["loss"] for r in y["log"]]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """A tiny drive and each command's uninterrupted run, with its wall time."""
    root = tmp_path_factory.mktemp("faults")
    write_sequence(root / "data")
    runs = {}
    for command in ("build-maps", "train"):
        out = root / f"reference-{command}"
        runs[command] = (out, _run(_args(command, root / "data"), out))
    return {"data": root / "data", "runs": runs}


@pytest.mark.parametrize("seed", [0, *SLOW_SEEDS])
@pytest.mark.parametrize("command", ["build-maps", "train"])
def test_killed_then_rerun_equals_an_uninterrupted_run(reference, tmp_path, command, seed):
    full, seconds = reference["runs"][command]
    args = _args(command, reference["data"])
    out = tmp_path / "out"
    # Past the interpreter's start (a kill before it is a kill of nothing), before the end.
    after = random.Random(f"{command}-{seed}").uniform(0.25, 1.0) * seconds
    _killed(args, out, after)
    again = args + (["--resume"] if (out / "checkpoint.pt").exists() else [])
    _run(again, out)

    assert _files(out) == _files(full)  # no INCOMPLETE, no temporary file, nothing missing
    assert not [p for p in out.rglob(".*")]
    assert (out / "config.yaml").read_text() == (full / "config.yaml").read_text()
    if command == "build-maps":
        _same_maps(full, out)
    else:
        _same_maps(full / "maps", out / "maps")
        _same_model(full, out)
        x, y = ((d / "log.csv").read_text().splitlines() for d in (full, out))
        assert len(x) == len(y) == 4

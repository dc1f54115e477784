"""Every command's failure paths listed by its --help (a missing input, a missing or invalid
configuration, an output under a file, a missing model) end in one line
``terracld: error: …``, exit status 2, no traceback and nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer

from conftest import write_rellis_sequence
from terracld.cli.main import app
from test_faults import cli

COMMANDS = typer.main.get_command(app).commands


def base_args(name: str, root: Path) -> list[str]:
    """Valid values for the required parameters of command ``name`` (and ``--out``)."""
    data, out = root / "data", root / "out"
    values = {"data": str(data), "model": str(root / "model.pt"), "out": str(out)}
    values.update(seq="00000", train_seq="00000", test_seq="00000", val_seq="00000")
    args: list[str] = []
    for p in COMMANDS[name].params:
        if not (p.required or p.name in ("out", "model")):
            continue
        value = values[p.name]
        args += [value] if p.param_type_name == "argument" else [p.opts[0], value]
    return args


def faults(name: str, root: Path) -> list[tuple[str, list[str], str]]:
    """(fault, arguments, the path or text the line names) of command ``name``."""
    params = {p.name: p for p in COMMANDS[name].params}
    args = base_args(name, root)
    out: list[tuple[str, list[str], str]] = []
    if "data" in params and "model" not in params:  # with a model: the model is read first
        missing = [str(root / "missing") if a == str(root / "data") else a for a in args]
        out.append(("missing data", missing, str(root / "missing")))
    if "config" in params:
        out.append(("missing config", [*args, "--config", str(root / "c.yaml")], "c.yaml"))
    if "set_" in params:
        out.append(("unknown setting", [*args, "--set", "grid.no_such=1"], "unknown key"))
        out.append(("invalid value", [*args, "--set", "grid.cell_size=-0.2"], "cell_size"))
    if "out" in params:
        under = [str(root / "file" / "out") if a == str(root / "out") else a for a in args]
        if str(root / "file" / "out") in under:
            out.append(("out under a file", under, str(root / "file")))
    if "model" in params:
        out.append(("missing model", args, str(root / "model.pt")))
    return out


CASES = [(name, fault) for name in COMMANDS for fault, _, _ in faults(name, Path("/x"))]


@pytest.mark.parametrize(("name", "fault"), CASES, ids=[f"{n}-{f}" for n, f in CASES])
def test_each_failure_is_one_line_exit_2_and_nothing_written(
    tmp_path: Path, capsys, name: str, fault: str
):
    write_rellis_sequence(tmp_path / "data")
    (tmp_path / "file").write_text("a file\n")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    (case,) = [(a, needle) for f, a, needle in faults(name, tmp_path) if f == fault]
    args, needle = case
    code, _, err = cli(capsys, name, *args)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("terracld: error: "), err
    assert needle in lines[0] and "Traceback" not in err, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before

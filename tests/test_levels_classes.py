"""``terracld classes`` on a tiny trained model: the levels file, the page and the pictures it
writes, and the levels file applied to the model with ``--levels``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from terracld.cli.main import app
from terracld.levels.file import LEVEL_BY_NAME, NAME_OF, read_levels_file
from test_faults import cli, one_line_error
from test_learning_cli import TINY, write_sequence

SETS = [a for s in TINY for a in ("--set", s)]


def invoke(*args: str | Path) -> str:
    res = CliRunner().invoke(app, [*map(str, args)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


@pytest.fixture(scope="module")
def shown(tmp_path_factory) -> dict[str, Path]:
    """A tiny drive, a model trained on it (1 epoch) and ``terracld classes`` of the model."""
    root = tmp_path_factory.mktemp("classes")
    write_sequence(root / "data")
    run = root / "run"
    invoke("train", root / "data", "--seq", "00000", "--out", run, "--epochs", "1", "-q", *SETS)
    out = root / "classes"
    printed = invoke("classes", run / "model.pt", "--data", root / "data", "--out", out, "-q",
                     *SETS)  # fmt: skip
    (root / "printed.txt").write_text(printed)
    return {"root": root, "data": root / "data", "model": run / "model.pt", "out": out}


def test_classes_writes_levels_page_and_pictures(shown: dict[str, Path]) -> None:
    import torch

    out = shown["out"]
    meta = torch.load(shown["model"], weights_only=False)
    k = len(meta["levels"])
    names = read_levels_file(out / "levels.yaml", k)
    assert names == [NAME_OF[int(v)] for v in meta["levels"]]
    body = yaml.safe_load((out / "levels.yaml").read_text())
    assert body["model"] == str(shown["model"]) and body["k"] == k
    for c, entry in enumerate(body["classes"]):
        assert entry["class"] == c and isinstance(entry["why"], str) and entry["why"]
        assert isinstance(entry["cells"], int)
        assert set(entry["shares"]) == set(LEVEL_BY_NAME)
        for key in ("median_dz", "penetration", "slope"):
            assert entry[key] is None or isinstance(entry[key], float)
    page = (out / "classes.md").read_text()
    assert f"--levels {out / 'levels.yaml'}" in page
    for c in range(k):
        picture = out / "png" / f"class_{c:02d}.png"
        assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", picture
        assert f"## Class {c}: {names[c]}" in page and f"(png/class_{c:02d}.png)" in page
    printed = (shown["root"] / "printed.txt").read_text().splitlines()
    assert printed[0].split()[:3] == ["class", "level", "share"]
    assert len(printed) == 1 + k + 3 and printed[-3] == f"wrote {out / 'levels.yaml'}"
    assert not list(out.rglob(".*")), "temporary files left behind"


def test_edited_levels_file_changes_that_class_alone(shown: dict[str, Path]) -> None:
    root, out = shown["root"], shown["out"]
    common = [shown["data"], "--seq", "00000", "--frames", "2,5", "--model", shown["model"]]
    common += ["--maps", out / "maps", "--no-png", "-q", *SETS, "--set", "levels.stages=[]"]
    invoke("predict", *common, "--out", root / "P1")
    with np.load(root / "P1" / "P_000002.npz") as z:
        cls, before = z["class"], z["level"]
    with np.load(root / "P1" / "P_000005.npz") as z:
        cls, before = np.stack([cls, z["class"]]), np.stack([before, z["level"]])
    present = np.unique(cls[cls != 255])
    assert len(present), "no class predicted"
    edited_class = int(present[np.argmax([(cls == c).sum() for c in present])])
    body = yaml.safe_load((out / "levels.yaml").read_text())
    old = body["classes"][edited_class]["level"]
    new = "non_traversable" if old != "non_traversable" else "traversable"
    body["classes"][edited_class]["level"] = new
    edited = root / "edited.yaml"
    edited.write_text(yaml.safe_dump(body, sort_keys=False, allow_unicode=True))

    invoke("predict", *common, "--levels", edited, "--out", root / "P2")
    after = np.stack([np.load(root / "P2" / f"P_{t:06d}.npz")["level"] for t in (2, 5)])
    changed = before != after
    assert np.array_equal(changed, cls == edited_class)
    assert (after[changed] == LEVEL_BY_NAME[new]).all()


@pytest.mark.parametrize("problem", ["count", "name"])
def test_bad_levels_file_is_one_line_error(
    shown: dict[str, Path], tmp_path: Path, capsys, problem: str
) -> None:
    body = yaml.safe_load((shown["out"] / "levels.yaml").read_text())
    if problem == "count":
        body["classes"] = body["classes"][:-1]
        needle = "classes"
    else:
        body["classes"][1]["level"] = "muddy"
        needle = "'muddy'"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(body, sort_keys=False))
    args = ["predict", shown["data"], "--seq", "00000", "--frames", "2", "--model"]
    args += [shown["model"], "--maps", shown["out"] / "maps", "--no-png", "-q", *SETS]
    result = cli(capsys, *args, "--levels", bad, "--out", tmp_path / "P")
    one_line_error(result, bad, needle)


def test_classes_refuses_bad_inputs(shown: dict[str, Path], tmp_path: Path, capsys) -> None:
    missing = tmp_path / "none" / "model.pt"
    base = ["--data", shown["data"], "--out", tmp_path / "c", "-q", *SETS]
    one_line_error(cli(capsys, "classes", missing, *base), missing, "not found")
    result = cli(capsys, "classes", shown["model"], *base, "--seq", "nope")
    one_line_error(result, shown["data"] / "nope", "no such sequence")


def test_classes_refuses_maps_of_other_channels(
    shown: dict[str, Path], tmp_path: Path, capsys
) -> None:
    import torch

    blob = torch.load(shown["model"], weights_only=False)
    blob["channels"] = list(reversed(blob["channels"]))
    other = tmp_path / "run" / "model.pt"
    other.parent.mkdir()
    torch.save(blob, other)
    out = tmp_path / "c"
    result = cli(capsys, "classes", other, "--data", shown["data"], "--out", out, "--frames",
                 "0", "-q", *SETS)  # fmt: skip
    one_line_error(result, out / "maps", "differ from the model's")

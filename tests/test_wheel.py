"""A wheel that works alone: ``pip wheel .`` builds it, and ``terracld demo`` runs from it.

The wheel is built from a copy of the files a source distribution holds (``pyproject.toml``,
``README.md``, ``src/``), installed into a fresh virtual environment, and ``terracld demo`` runs
there from a folder outside the repository, with no ``PYTHONPATH``: nothing of the checkout can
be imported, so a module or data file left out of the wheel fails the run.

So that this runs in seconds in the default suite, the fresh environment is given the pinned
third-party packages already installed for the tests (one ``.pth`` line, which puts that
``site-packages`` after its own and does not run the ``.pth`` files there, so the editable
install of terracld stays invisible) and the wheel is installed with ``--no-deps``; the test
then checks that every dependency the wheel declares is met at exactly its pinned version. The
``slow`` variant lets pip resolve and install every dependency into an empty environment.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

from test_report_html import check_html_report

REPO = Path(__file__).resolve().parents[1]
DEMO = [
    "demo",
    "--frames",
    "30",
    "--columns",
    "512",
    "--methods",
    "rule",
    "--test-frames",
    "0:30:15",
]


def run(*cmd: str | Path, cwd: Path, timeout: float = 600) -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "TERRACLD_REAL_DATA")}
    res = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )
    assert res.returncode == 0, f"{cmd}: {res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    return res.stdout


def build_wheel(tmp: Path) -> Path:
    """``pip wheel .`` in a copy of the sources; the wheel's path."""
    source = tmp / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, source / name)
    junk = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.pyc")
    shutil.copytree(REPO / "src", source / "src", ignore=junk)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    run(*pip, "wheel", ".", "--no-deps", "--no-build-isolation", "-w", tmp / "dist", cwd=source)
    (wheel,) = (tmp / "dist").glob("terracld-*.whl")
    return wheel


def fresh_venv(tmp: Path, with_pip: bool) -> Path:
    venv = tmp / "venv"
    run(sys.executable, "-m", "venv", *([] if with_pip else ["--without-pip"]), venv, cwd=tmp)
    return venv / "bin" / "python"


def demo_runs(python: Path, tmp: Path) -> None:
    where = run(python, "-c", "import terracld; print(terracld.__file__)", cwd=tmp)
    assert Path(where.strip()).is_relative_to(python.parent.parent), where  # the wheel's copy
    out = tmp / "demo"
    run(python.parent / "terracld", *DEMO, "--out", out, "-q", cwd=tmp)
    assert (out / "experiment" / "metrics.json").is_file()
    check_html_report(out / "experiment" / "report.md")


PINS_MET = """
import importlib.metadata as md
for req in md.requires("terracld"):
    if "extra ==" in req:
        continue
    name, _, pin = req.partition("==")
    assert pin, req
    got = md.version(name.strip())
    assert got.split("+")[0] == pin.strip(), f"{name}: {got}, the wheel pins {pin}"
print("ok")
"""


def test_the_wheel_alone_runs_the_demo(tmp_path: Path):
    wheel = build_wheel(tmp_path)
    python = fresh_venv(tmp_path, with_pip=False)
    (purelib,) = python.parent.parent.glob("lib/python*/site-packages")
    (purelib / "zz_test_dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", "--python", python]
    run(*pip, "install", "--no-deps", "--no-index", wheel, cwd=tmp_path)
    assert run(python, "-c", PINS_MET, cwd=tmp_path).strip() == "ok"
    demo_runs(python, tmp_path)


@pytest.mark.slow
@pytest.mark.timeout(3600)  # pip downloads and unpacks torch and the rest
def test_the_wheel_installs_its_dependencies_and_runs_the_demo(tmp_path: Path):
    wheel = build_wheel(tmp_path)
    python = fresh_venv(tmp_path, with_pip=True)
    run(python, "-m", "pip", "install", "-q", wheel, cwd=tmp_path, timeout=1800)
    demo_runs(python, tmp_path)

"""A wheel that works alone: ``pip wheel .`` builds it, and ``terracld demo`` runs from it.

The wheel is built from a copy of the files a source distribution holds (``pyproject.toml``,
``README.md``, ``src/``) and installed into a fresh virtual environment. There, from a folder
outside the repository and with no ``PYTHONPATH`` (nothing of the checkout can be imported), the
installed package holds every module and data file of ``src/terracld`` and ``terracld config``
runs; the ``slow`` tests run ``terracld demo`` there too (its numba kernels compile afresh in
a new environment, most of a minute).

So that this runs in seconds in the default suite, the fresh environment is given the pinned
third-party packages already installed for the tests (one ``.pth`` line, which puts that
``site-packages`` after its own and does not run the ``.pth`` files there, so the editable
install of terracld stays invisible) and the wheel is installed with ``--no-deps``; the test
then checks that every dependency the wheel declares is met at exactly its pinned version. The
``slow`` variant lets pip resolve and install every dependency into an empty environment, from
the sources pip is configured with (its index, ``extra-index-url``, ``find-links``); with the
index unreachable it installs from the local sources alone, and it is skipped, with the reason,
when those do not hold every pinned dependency.
"""

from __future__ import annotations

import os
import re
import shutil
import site
import subprocess
import sys
import tomllib
import urllib.error
import urllib.request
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


def run(
    *cmd: str | Path, cwd: Path, timeout: float = 600, env: dict[str, str] | None = None
) -> str:
    """``cmd``'s output; ``env`` is added to the environment (without ``PYTHONPATH``)."""
    env = {
        **{k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "TERRACLD_REAL_DATA")},
        **(env or {}),
    }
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


def wheel_beside_the_test_packages(tmp: Path) -> Path:
    """The python of a fresh environment holding the wheel, its pins met by the packages
    installed for the tests."""
    wheel = build_wheel(tmp)
    python = fresh_venv(tmp, with_pip=False)
    (purelib,) = python.parent.parent.glob("lib/python*/site-packages")
    (purelib / "zz_test_dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", "--python", python]
    run(*pip, "install", "--no-deps", "--no-index", wheel, cwd=tmp)
    assert run(python, "-c", PINS_MET, cwd=tmp).strip() == "ok"
    return python


def package_files(root: Path) -> set[str]:
    junk = ("__pycache__", ".pyc", ".egg-info")
    return {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and not any(j in p.as_posix() for j in junk)
    }


def test_the_wheel_holds_every_module_and_data_file(tmp_path: Path):
    python = wheel_beside_the_test_packages(tmp_path)
    where = run(python, "-c", "import terracld; print(terracld.__file__)", cwd=tmp_path)
    installed = Path(where.strip()).parent
    assert installed.is_relative_to(python.parent.parent), where  # the wheel's copy
    assert package_files(installed) == package_files(REPO / "src" / "terracld")
    printed = run(python.parent / "terracld", "config", cwd=tmp_path)
    assert "learning:" in printed and "vehicle:" in printed


@pytest.mark.slow
def test_the_wheel_alone_runs_the_demo(tmp_path: Path):
    demo_runs(wheel_beside_the_test_packages(tmp_path), tmp_path)


PYPI = "https://pypi.org/simple"


def configured_index() -> str:
    """The index URL pip installs from: ``PIP_INDEX_URL``, else its configuration, else PyPI."""
    if os.environ.get("PIP_INDEX_URL"):
        return os.environ["PIP_INDEX_URL"]
    listed = subprocess.run(
        [sys.executable, "-m", "pip", "config", "list"], capture_output=True, text=True
    ).stdout.splitlines()
    found = dict(line.split("=", 1) for line in listed if "=" in line)
    for key in ("install.index-url", "global.index-url"):
        if key in found:
            return found[key].strip("'\"")
    return PYPI


def index_unreachable(index: str, project: str, timeout: float = 5.0) -> str | None:
    """Why ``index`` does not serve ``project``'s page (within ``timeout`` seconds); None when
    it does. An error status counts as unreachable: a proxy in the way answers one too."""
    page = f"{index.rstrip('/')}/{re.sub(r'[-_.]+', '-', project).lower()}/"
    if page.startswith("file:"):
        path = Path(urllib.request.url2pathname(page.removeprefix("file:")))
        return None if path.is_dir() else f"{path} is not a folder"
    try:
        urllib.request.urlopen(page, timeout=timeout).close()
    except urllib.error.HTTPError as err:
        return f"HTTP {err.code} for {page}"
    except (OSError, ValueError) as err:  # URLError, a timeout, a malformed URL
        return f"{type(err).__name__}: {getattr(err, 'reason', err)}"
    return None


def pinned_dependencies() -> list[str]:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]


def local_sources_env(tmp: Path) -> dict[str, str]:
    """The environment that makes pip read only its local sources: the index is an empty folder
    (pip passes over it), ``extra-index-url`` and ``find-links`` stay as configured, and any
    remote one among them fails at once rather than after pip's retries."""
    empty = tmp / "no-index"
    empty.mkdir()
    return {"PIP_INDEX_URL": empty.as_uri(), "PIP_RETRIES": "0", "PIP_DEFAULT_TIMEOUT": "10"}


def unresolvable(requirements: list[str], env: dict[str, str], tmp: Path) -> str | None:
    """pip's last error when it cannot resolve ``requirements`` (and what they depend on) from
    the sources ``env`` leaves it; None when it can. A dry run: nothing is installed."""
    listed = tmp / "requirements.txt"
    listed.write_text("\n".join(requirements) + "\n")
    pip = [sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "-q"]
    res = subprocess.run(
        [*pip, "-r", str(listed)],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )
    if res.returncode == 0:
        return None
    errors = [line for line in res.stderr.splitlines() if line.startswith("ERROR")]
    return errors[-1] if errors else res.stderr.strip()[-300:]


def install_sources(tmp: Path) -> dict[str, str]:
    """The environment for pip to install the pinned dependencies with: pip's own when its index
    answers, its local sources alone when not. Skips the test when neither can serve them."""
    index = configured_index()
    pins = pinned_dependencies()
    why = index_unreachable(index, re.split(r"[\s<>=!~;\[]", pins[0], maxsplit=1)[0])
    if why is None:
        return {}
    env = local_sources_env(tmp)
    missing = unresolvable(pins, env, tmp)
    if missing is not None:
        pytest.skip(
            f"pip's index {index} cannot be read ({why}) and its local sources "
            f"(extra-index-url, find-links) do not hold every pinned dependency: {missing}"
        )
    return env


@pytest.mark.slow
@pytest.mark.needs_index
@pytest.mark.timeout(3600)  # pip downloads and unpacks torch and the rest
def test_the_wheel_installs_its_dependencies_and_runs_the_demo(tmp_path: Path):
    """pip resolves the wheel's pins from its index, or offline from its local sources; the
    test is skipped when the index is unreachable and the local sources lack a pin."""
    env = install_sources(tmp_path)
    wheel = build_wheel(tmp_path)
    python = fresh_venv(tmp_path, with_pip=True)
    run(python, "-m", "pip", "install", "-q", wheel, cwd=tmp_path, timeout=1800, env=env)
    demo_runs(python, tmp_path)

"""Errors that the CLI reports as one line and a non-zero exit status."""

from __future__ import annotations

from pathlib import Path


class TerraError(Exception):
    """An error caused by the user's input or configuration, not by a bug: the CLI prints
    ``str(error)`` on one line and exits with status 2, no traceback."""


class InputError(TerraError):
    """A problem with an input file or folder; the message names the path."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(TerraError):
    """An invalid configuration value."""

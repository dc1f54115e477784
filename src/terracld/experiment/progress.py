"""Progress over an experiment's frames: ``progress(items, total, description)`` yields the
items, showing how far it has come (a rich bar in the commands, nothing in :func:`no_progress`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable

Progress = Callable[[Iterable, int, str], Iterable]


def no_progress(items: Iterable, total: int, description: str) -> Iterable:
    return items

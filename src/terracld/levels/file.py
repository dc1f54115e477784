"""A levels file: one level per learned class, written by ``terracld classes``, edited by a
user and applied to a trained model without retraining (``--levels FILE``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from terracld.data.ontology import Level
from terracld.errors import ConfigError, InputError
from terracld.io import atomic_write_text

FORMAT = "terracld-levels/1"
LEVEL_BY_NAME = {
    "traversable": Level.TRAVERSABLE,
    "risky": Level.RISKY,
    "non_traversable": Level.NON_TRAVERSABLE,
}
NAME_OF = {int(v): k for k, v in LEVEL_BY_NAME.items()}


def explicit_levels(mapping: Sequence[str], k: int) -> list[Level]:
    """The user's level names, one per class."""
    if len(mapping) != k:
        raise ConfigError(f"levels.mapping has {len(mapping)} entries for K = {k} classes")
    return [LEVEL_BY_NAME[name] for name in mapping]


def write_levels_file(
    path: str | Path, levels: Sequence[int], rows: Sequence[dict[str, Any]], model: str = ""
) -> None:
    """``path``: the class table ``levels`` with, per class, the fields of ``rows`` (why,
    statistics) as a guide to whoever edits it."""
    import yaml

    classes = [
        {"class": c, "level": NAME_OF[int(v)], **(rows[c] if c < len(rows) else {})}
        for c, v in enumerate(levels)
    ]
    head = (
        "# terracld levels file: the level of each learned class. Edit a `level`\n"
        "# (traversable, risky or non_traversable) and apply it to the model without\n"
        "# retraining: terracld predict|stream|experiment ... --levels THIS_FILE\n"
    )
    body = {"format": FORMAT, "model": model, "k": len(levels), "classes": classes}
    atomic_write_text(path, head + yaml.safe_dump(body, sort_keys=False, allow_unicode=True))


def read_levels_file(path: str | Path, k: int | None = None) -> list[str]:
    """The level names of a levels file, class by class (an InputError naming the file and the
    problem otherwise); ``k``: the classes the model has."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise InputError(path, f"cannot read the levels file ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise InputError(path, f"not a levels file: invalid YAML{where}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(path, f"not a levels file (no 'format: {FORMAT}')")
    classes = data.get("classes")
    if not isinstance(classes, list) or not classes:
        raise InputError(path, "no 'classes' list")
    names: dict[int, str] = {}
    for entry in classes:
        if not isinstance(entry, dict) or "class" not in entry or "level" not in entry:
            raise InputError(path, f"a class entry needs 'class' and 'level': {entry!r}")
        c, level = entry["class"], entry["level"]
        if not isinstance(c, int) or c < 0 or c in names:
            raise InputError(path, f"class {c!r}: not a new class number")
        if level not in LEVEL_BY_NAME:
            known = ", ".join(LEVEL_BY_NAME)
            raise InputError(path, f"class {c}: level {level!r} is not one of {known}")
        names[c] = level
    if sorted(names) != list(range(len(names))):
        raise InputError(path, f"classes must be 0 to {len(names) - 1}, each once")
    if k is not None and len(names) != k:
        raise InputError(path, f"{len(names)} classes for a model of K = {k}")
    return [names[c] for c in range(len(names))]

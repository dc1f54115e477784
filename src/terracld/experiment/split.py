"""The sequences and frames of an experiment's three roles: training, validation and test.

A role holds one sequence or several, typed on the command line as a list and ranges:
``00-05`` (every name from 00 to 05, zero-padded like its ends), ``06,07``, ``00-02,05``. Each
role's frame selection (``data/selection.py``) applies to every sequence of the role. A frame of
an experiment is a :class:`FrameKey`: its sequence and its frame number.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from terracld.errors import TerraError

_RANGE = re.compile(r"^(\d+)-(\d+)$")


class FrameKey(NamedTuple):
    """One frame of an experiment: ``(sequence, frame number)``."""

    sequence: str
    index: int


def parse_sequences(spec: str | Sequence[str]) -> tuple[str, ...]:
    """The sequence names of ``spec`` (``00-05``, ``06,07``, or names already split), in
    order, each once."""
    parts = [spec] if isinstance(spec, str) else list(spec)
    names: list[str] = []
    for part in (p.strip() for chunk in parts for p in chunk.split(",")):
        if not part:
            raise TerraError(f"sequence list {spec!r}: empty part")
        m = _RANGE.match(part)
        if m is None:
            names.append(part)
            continue
        lo, hi = int(m[1]), int(m[2])
        if hi < lo:
            raise TerraError(f"sequence list {spec!r}: range {part} runs backwards")
        width = len(m[1])
        names.extend(f"{i:0{width}d}" for i in range(lo, hi + 1))
    return tuple(dict.fromkeys(names))


@dataclass(frozen=True)
class Split:
    """The sequences of each role and the frame selection that applies to each of them
    (``None``: the role's default, see ``experiment/protocol.py``)."""

    train: tuple[str, ...]
    test: tuple[str, ...]
    val: tuple[str, ...] = ()
    train_frames: str | None = None
    val_frames: str | None = None
    test_frames: str | None = None

    @classmethod
    def of(
        cls,
        train: str | Sequence[str],
        test: str | Sequence[str],
        val: str | Sequence[str] | None = None,
        train_frames: str | None = None,
        val_frames: str | None = None,
        test_frames: str | None = None,
    ) -> Split:
        """A split from sequence lists as typed (``00-05``) or as names; roles that share a
        sequence, or a role without one, are refused."""
        split = cls(
            parse_sequences(train),
            parse_sequences(test),
            parse_sequences(val) if val else (),
            train_frames,
            val_frames,
            test_frames,
        )
        if not split.train or not split.test:
            raise TerraError("an experiment needs a training and a test sequence")
        seen: dict[str, str] = {}
        for role, names in split.roles().items():
            for name in names:
                if name in seen:
                    raise TerraError(
                        f"sequence {name} is in the {seen[name]} and the {role} sequences: "
                        "the roles must not share a sequence"
                    )
                seen[name] = role
        return split

    def roles(self) -> dict[str, tuple[str, ...]]:
        """``{"training": …, "validation": …, "test": …}``, the validation role only when set."""
        out = {"training": self.train, "validation": self.val, "test": self.test}
        return {k: v for k, v in out.items() if v}

    def check(self, available: Iterable[str], root: object) -> None:
        """Refuse a sequence the dataset at ``root`` lacks, naming the ones it has."""
        have = list(available)
        for role, names in self.roles().items():
            missing = [n for n in names if n not in have]
            if missing:
                raise TerraError(
                    f"{root}: the {role} sequences name {', '.join(missing)}, which the "
                    f"dataset lacks (it has {', '.join(have) or 'none'})"
                )


def role_name(names: Sequence[str]) -> str:
    """The sequences of a role as one label: ``00``, or ``00-05`` for a run, else ``00,03``."""
    if len(names) == 1:
        return names[0]
    if all(n.isdigit() and len(n) == len(names[0]) for n in names):
        numbers = [int(n) for n in names]
        if numbers == list(range(numbers[0], numbers[0] + len(numbers))):
            return f"{names[0]}-{names[-1]}"
    return ",".join(names)


def frame_label(key: FrameKey, single: bool) -> str:
    """The frame's name in file names: ``000012``, or ``08_000012`` when its role has several
    sequences."""
    return f"{key.index:06d}" if single else f"{key.sequence}_{key.index:06d}"


def spread_over(keys: Sequence[FrameKey], count: int | None) -> list[FrameKey]:
    """``count`` of ``keys`` spread evenly along them in order (all of them when fewer)."""
    if count is None:
        return list(keys)
    from terracld.learning.inputs import spread_key_frames

    return [keys[i] for i in spread_key_frames(range(len(keys)), count)]

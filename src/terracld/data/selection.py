"""Frame selections as typed on the command line.

``all`` (or empty): every frame. ``0-49``: an inclusive range. ``0:2000:40``: start, stop
(exclusive) and step, as a Python slice of frame numbers. ``1,5,9``: a list. Parts combine with
commas: ``0-9,20,100:200:10``. A frame a selection names that the sequence lacks is an error;
a slice or range only takes the frames that exist within it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from terracld.errors import TerraError

_RANGE = re.compile(r"^(\d+)-(\d+)$")
_SLICE = re.compile(r"^(\d*):(\d*)(?::(\d+))?$")


def parse_selection(spec: str | None, available: Sequence[int]) -> list[int]:
    """Frame numbers named by ``spec``, sorted and unique, all of them in ``available``."""
    have = sorted(set(int(i) for i in available))
    if spec is None or spec.strip().lower() in ("", "all"):
        return have
    have_set = set(have)
    chosen: set[int] = set()
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            raise TerraError(f"frame selection {spec!r}: empty part")
        if m := _RANGE.match(part):
            lo, hi = int(m[1]), int(m[2])
            if hi < lo:
                raise TerraError(f"frame selection {spec!r}: range {part} runs backwards")
            chosen.update(i for i in have if lo <= i <= hi)
        elif m := _SLICE.match(part):
            start = int(m[1]) if m[1] else 0
            stop = int(m[2]) if m[2] else (have[-1] + 1 if have else 0)
            step = int(m[3]) if m[3] else 1
            if step < 1:
                raise TerraError(f"frame selection {spec!r}: step must be >= 1")
            # Clipped before it is expanded: ``0:10**20`` takes what exists, at once.
            part_range = range(start, min(stop, have[-1] + 1 if have else 0), step)
            chosen.update(i for i in have if i in part_range)
        elif part.isdigit():
            i = int(part)
            if i not in have_set:
                raise TerraError(f"frame selection {spec!r}: the sequence has no frame {i}")
            chosen.add(i)
        else:
            raise TerraError(
                f"frame selection {spec!r}: cannot read {part!r} "
                "(use all, 0-49, 0:2000:40 or 1,5,9)"
            )
    if not chosen:
        raise TerraError(f"frame selection {spec!r} names no frame of the sequence")
    return sorted(chosen)

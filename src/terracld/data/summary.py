"""Per-sequence statistics: frame counts, points a frame, class histograms, route length."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from terracld.data.base import DatasetReader
from terracld.data.poses import route_length
from terracld.data.selection import parse_selection


@dataclass
class FrameStats:
    index: int
    n_raw: int
    n_valid: int
    n_padding: int
    n_nonfinite: int
    histogram: dict[str, int] | None  # class name -> points (all rows, padding included)


@dataclass
class SequenceSummary:
    name: str
    path: str
    n_frames: int  # frames in the sequence
    has_labels: bool
    has_poses: bool
    route_length: float | None  # m, along the poses of the scans
    path_after: int = 0  # poses past the last scan (the vehicle's later path)
    route_after: float = 0.0  # m, along them from the last scan's pose
    frames: list[FrameStats] = field(default_factory=list)  # the frames read

    def total_histogram(self) -> dict[str, int]:
        total: dict[str, int] = {}
        for f in self.frames:
            for name, n in (f.histogram or {}).items():
                total[name] = total.get(name, 0) + n
        return dict(sorted(total.items(), key=lambda kv: -kv[1]))


def class_histogram(labels: np.ndarray, names: Callable[[int], str]) -> dict[str, int]:
    ids, counts = np.unique(labels, return_counts=True)
    return {names(int(i)): int(c) for i, c in zip(ids, counts, strict=True)}


def summarise_sequence(
    dataset: DatasetReader,
    name: str,
    selection: str | None = None,
    progress: bool = False,
) -> SequenceSummary:
    """Statistics of the selected frames of sequence ``name``, read one by one; histograms
    count every row of the file, padding (void) included."""
    seq = dataset.sequence(name)
    chosen = parse_selection(selection, seq.indices)
    poses = seq.poses
    summary = SequenceSummary(
        name=name,
        path=str(seq.path),
        n_frames=len(seq.indices),
        has_labels=seq.has_labels,
        has_poses=poses is not None,
        route_length=route_length(poses) if poses is not None else None,
    )
    after = getattr(seq, "path_after", None)  # readers without a later path have none
    if poses is not None and after is not None and len(after):
        summary.path_after = len(after)
        summary.route_after = route_length(np.concatenate([poses[-1:], after]))
    frames = seq.frames(chosen, keep_padding=True)
    if progress:
        from rich.progress import track

        frames = track(frames, total=len(chosen), description=f"reading {name}", transient=True)
    for frame in frames:
        hist = None
        if frame.labels is not None:
            hist = class_histogram(frame.labels, dataset.ontology.name_of)
        summary.frames.append(
            FrameStats(
                frame.index, frame.n_raw, frame.n_valid, frame.n_padding, frame.n_nonfinite, hist
            )
        )
    return summary

"""Any readable sequence -> the RELLIS-3D layout (e.g. a ROS bag, for tools that want folders)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from terracld.data.base import SequenceReader
from terracld.data.poses import write_poses
from terracld.data.rellis3d import POSES, write_frame


def convert_sequence(
    seq: SequenceReader,
    out_dir: Path,
    selection: str | None = None,
    progress: Callable[[Iterable], Iterable] | None = None,
) -> int:
    """Write the selected frames of ``seq`` to ``out_dir`` (one RELLIS-3D sequence folder),
    renumbered 0, 1, …; ``poses.txt`` holds the LiDAR poses relative to the first written scan;
    padding rows are kept. Returns the number of frames written."""
    frames = seq.frames(selection, keep_padding=True)
    if progress is not None:
        frames = progress(frames)
    poses = []
    count = 0
    for count, frame in enumerate(frames, start=1):
        write_frame(out_dir, count - 1, frame.points, frame.labels)
        if frame.pose is not None:
            poses.append(frame.pose)
    if poses and len(poses) == count:
        stacked = np.stack(poses)  # (S, 4, 4)
        write_poses(out_dir / POSES, np.linalg.inv(stacked[0]) @ stacked)
    return count

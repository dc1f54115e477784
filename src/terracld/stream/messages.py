"""What the loop of ``terracld stream --learn`` sends its learner: in drive order, every fused
frame's pose and, when one is due, a key frame's F_t; and, once, that the drive has ended."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from terracld.mapping.grid import LocalGrid


@dataclass(frozen=True)
class DrivenPose:
    """One fused frame's pose, as the loop reached it."""

    position: int  # the frame's place in the drive (frames fused before it)
    stamp: float  # s, its scan time
    pose: np.ndarray  # (4, 4) T^WL


@dataclass(frozen=True)
class KeyMap:
    """A key frame's F_t, sent for the learner to label and learn from."""

    position: int  # its place in the drive
    frame: int  # its frame number
    features: np.ndarray  # (C, n, n) float16 F_t
    channels: tuple[str, ...]
    grid: LocalGrid


@dataclass(frozen=True)
class LoopMessage:
    """What the loop sends the learner: the poses fused since its last message, a key frame's
    F_t when one is due, and whether the drive has ended."""

    poses: list[DrivenPose]
    key: KeyMap | None = None
    stop: bool = False

"""What the learner of ``stream --learn`` keeps of the drive: key frames labelled from the
poses reached (:class:`Labeller`) in a bounded uniform sample of the drive (:class:`Reservoir`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from terracld.labels.footprint import positive_mask
from terracld.mapping.grid import LocalGrid

if TYPE_CHECKING:
    from terracld.config import TerraConfig


@dataclass
class KeyFrame:
    """A labelled key frame of the reservoir."""

    uid: int  # order of labelling: a relabelled key frame gets a new one
    position: int  # position in the drive (frames fused before it): the key frame's identity
    frame: int  # the frame's number in its recording
    features: np.ndarray  # (C, n, n) float32 F_t
    positive: np.ndarray  # (n, n) bool G_p
    grid: LocalGrid
    labelled_until: int  # drive position of the last pose its label used
    complete: bool = True  # False: labelled from the poses so far, relabelled when complete


class Reservoir:
    """At most ``capacity`` key frames, a uniform sample of all offered (algorithm R)."""

    def __init__(self, capacity: int, seed: int = 0) -> None:
        self.capacity = capacity
        self.items: list[KeyFrame] = []
        self.offered = 0
        self.rng = np.random.default_rng(seed)

    def offer(self, item: KeyFrame) -> int | None:
        """Keep ``item`` with probability capacity / offered; the slot it took, or None."""
        self.offered += 1
        if len(self.items) < self.capacity:
            self.items.append(item)
            return len(self.items) - 1
        slot = int(self.rng.integers(0, self.offered))
        if slot < self.capacity:
            self.items[slot] = item
            return slot
        return None

    def relabel(self, item: KeyFrame) -> int | None:
        """Put ``item`` in place of the held key frame of its position; that slot, or None
        when it is not held (sampling was decided when the key frame was first offered)."""
        for slot, held in enumerate(self.items):
            if held.position == item.position:
                self.items[slot] = item
                return slot
        return None


class Labeller:
    """Poses of the drive as they arrive, and key frames waiting for the poses of their label."""

    def __init__(self, cfg: TerraConfig) -> None:
        self.past, self.future = cfg.labels.past_frames, cfg.labels.future_frames
        self.contacts = np.asarray(cfg.vehicle.contact_points())
        self.t_lidar_body = np.linalg.inv(cfg.vehicle.body_to_lidar())
        self.poses: dict[int, np.ndarray] = {}  # drive position -> T^WB
        self.reached = -1  # the last drive position whose pose has arrived
        self.pending: list[tuple[int, int, np.ndarray, LocalGrid]] = []
        self.uids = 0

    def add_pose(self, position: int, lidar_pose: np.ndarray) -> None:
        self.poses[position] = lidar_pose @ self.t_lidar_body
        self.reached = max(self.reached, position)

    def add_key(self, position: int, frame: int, features: np.ndarray, grid: LocalGrid) -> KeyFrame:
        """The key frame labelled at once from the poses reached (the track behind the
        vehicle); it waits to be labelled again from its whole span (:meth:`ready`)."""
        self.pending.append((position, frame, features, grid))
        item = self._label(position, frame, features, grid)
        item.complete = False
        return item

    def left(self, grid: LocalGrid) -> bool:
        """Whether the vehicle, at its last pose, has left ``grid`` by more than its wheelbase:
        until it comes back, no later pose adds to that map's G_p."""
        xy = self.poses[self.reached][:2, 3] if self.reached in self.poses else None
        if xy is None:
            return False
        margin = float(np.abs(self.contacts).max())
        side = grid.n * grid.cell_size
        inside = (grid.x0 - margin <= xy[0] <= grid.x0 + side + margin) and (
            grid.y0 - margin <= xy[1] <= grid.y0 + side + margin
        )
        return not inside

    def ready(self, final: bool = False) -> list[KeyFrame]:
        """The key frames whose label is complete, labelled again from the poses reached: the pose
        of position + future has arrived, or the vehicle has left the key frame's map (a later
        return to it is not waited for), or the drive has ended (``final``)."""
        done, waiting = [], []
        for position, frame, features, grid in self.pending:
            if position + self.future <= self.reached or final or self.left(grid):
                done.append(self._label(position, frame, features, grid))
            else:
                waiting.append((position, frame, features, grid))
        self.pending = waiting
        oldest = min([p for p, *_ in waiting], default=self.reached) - self.past
        for position in [p for p in self.poses if p < oldest]:
            del self.poses[position]
        return done

    def _label(self, position: int, frame: int, features: np.ndarray, grid: LocalGrid) -> KeyFrame:
        lo = max(position - self.past, 0)
        hi = min(position + self.future, self.reached)
        span = [p for p in range(lo, hi + 1) if p in self.poses]
        local = np.stack([self.poses[p] for p in span])  # (S, 4, 4) T^WB, reached poses only
        t = span.index(position)
        positive = positive_mask(local, t, grid, self.contacts, self.past, self.future)
        self.uids += 1
        return KeyFrame(self.uids, position, frame, features, positive, grid, span[-1])

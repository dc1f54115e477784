"""The hand-over between the executor and the worker: one waiting scan, the latest wins."""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

Item = TypeVar("Item")


class LatestSlot(Generic[Item]):
    """At most one item; ``put`` never blocks and replaces a waiting item (counted in
    ``dropped``); ``take`` blocks. Thread-safe."""

    def __init__(self) -> None:
        self._item: Item | None = None
        self._full = False
        self._closed = False
        self._changed = threading.Condition()
        self.put_count = 0  # items put
        self.dropped = 0  # items replaced before they were taken

    def put(self, item: Item) -> bool:
        """Offer ``item``; whether it replaced a waiting one. Nothing is kept once closed."""
        with self._changed:
            if self._closed:
                return False
            replaced = self._full
            self.dropped += replaced
            self.put_count += 1
            self._item, self._full = item, True
            self._changed.notify()
            return replaced

    def take(self, timeout_s: float | None = None) -> Item | None:
        """The waiting item, emptying the slot; None after ``timeout_s`` s or once closed."""
        with self._changed:
            self._changed.wait_for(lambda: self._full or self._closed, timeout=timeout_s)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def close(self, drop_waiting: bool = True) -> bool:
        """Refuse further items and wake a waiting ``take``; an item already waiting is
        dropped (counted) unless ``drop_waiting`` is False, when ``take`` still gives it;
        whether one was dropped."""
        with self._changed:
            self._closed = True
            dropped = self._full and drop_waiting
            self.dropped += dropped
            if dropped:
                self._item, self._full = None, False
            self._changed.notify_all()
            return dropped

    @property
    def closed(self) -> bool:
        with self._changed:
            return self._closed

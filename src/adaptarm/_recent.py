"""The values a module keeps from its last calls: :class:`Recent`, a small store by key that
drops the value used longest ago once it holds too much. A bottom-layer module: every layer may
keep what it computed (the excitation of a motion, a run's noise, a validated table)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any


class Recent:
    """Values by key, the most recently used kept: at most ``limit`` in all, each counting
    ``size(value)`` (1 by default: ``limit`` values). Safe to use from several threads."""

    def __init__(self, limit: float, size: Callable[[Any], float] | None = None):
        self.limit = limit
        self._size = size
        self._held = 0.0
        self._values: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> Any:
        """The value kept under ``key`` (now the most recently used), or None."""
        with self._lock:
            value = self._values.get(key)
            if value is not None:
                self._values.move_to_end(key)
        return value

    def put(self, key: Hashable, value: Any) -> None:
        """Keep ``value`` under ``key``, then drop the values used longest ago while more than
        ``limit`` is held (a value larger than ``limit`` alone is not kept)."""
        with self._lock:
            old = self._values.pop(key, None)
            if old is not None:
                self._held -= self._weigh(old)
            self._values[key] = value
            self._held += self._weigh(value)
            while self._values and self._held > self.limit:
                _, gone = self._values.popitem(last=False)
                self._held -= self._weigh(gone)

    def _weigh(self, value: Any) -> float:
        return 1.0 if self._size is None else float(self._size(value))

    def __len__(self) -> int:
        return len(self._values)


__all__ = ["Recent"]

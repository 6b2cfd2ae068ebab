"""A fixed-size ring buffer of rows that one thread writes and another reads (index-based, no reallocation)."""

from __future__ import annotations

import threading

import numpy as np


class RingBuffer:
    """The last ``capacity`` rows of width ``width`` written; ``total`` counts every row ever written."""

    def __init__(self, capacity: int, width: int, dtype=np.float64) -> None:
        self._data = np.full((capacity, width), np.nan, dtype=dtype)
        self._lock = threading.Lock()
        self.capacity = capacity
        self.total = 0

    def extend(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows)
        k = len(rows)
        if k == 0:
            return
        if k > self.capacity:
            rows = rows[-self.capacity :]
        with self._lock:
            start = self.total % self.capacity
            n = len(rows)
            first = min(n, self.capacity - start)
            self._data[start : start + first] = rows[:first]
            if n > first:
                self._data[: n - first] = rows[first:]
            self.total += k

    def latest(self, n: int | None = None) -> tuple[np.ndarray, int]:
        """(rows oldest first, total written) for the last ``n`` rows (all held rows when None)."""
        with self._lock:
            held = min(self.total, self.capacity)
            n = held if n is None else min(n, held)
            end = self.total % self.capacity
            idx = (np.arange(end - n, end)) % self.capacity
            return self._data[idx].copy(), self.total

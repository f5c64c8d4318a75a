"""The in-memory cache of built materials under a memory budget (``BRDF_CACHE_MB``).

Built BRDFs are held in least-recently-used order; when their estimated memory (numpy
arrays reachable from the BRDF, plus exported table files kept for the table route) exceeds
the budget, the least recently used are unloaded, to be rebuilt on their next use. The
material just built or used is never the one evicted, so a single material larger than the
budget still answers. Each worker process has a cache of its own.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Callable

import numpy as np

from .entries import Entry


def estimate_nbytes(obj, _seen=None, _depth=0) -> int:
    """Bytes held in numpy arrays reachable from ``obj`` (attributes, containers)."""
    seen = set() if _seen is None else _seen
    if id(obj) in seen or _depth > 6:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj if obj.base is None else obj.base
        if obj is not base and id(base) in seen:
            return 0
        return obj.nbytes
    if isinstance(obj, (bytes, bytearray)):
        return len(obj)
    if isinstance(obj, dict):
        return sum(estimate_nbytes(v, seen, _depth + 1) for v in obj.values())
    if isinstance(obj, (list, tuple, set)):
        return sum(estimate_nbytes(v, seen, _depth + 1) for v in obj)
    attrs = getattr(obj, "__dict__", None)
    if attrs is not None and not isinstance(obj, type):
        return sum(estimate_nbytes(v, seen, _depth + 1) for v in attrs.values())
    return 0


class MemoryCache:
    """Loaded entries in least-recently-used order, kept within ``budget_bytes``."""

    def __init__(self, budget_bytes: float):
        self.budget_bytes = float(budget_bytes)
        self.evictions = 0
        #: called as ``on_change(loaded, nbytes, evicted)`` after every change (the metrics)
        self.on_change: Callable[[int, int, int], None] | None = None
        self._held: OrderedDict[str, Entry] = OrderedDict()
        self._lock = threading.RLock()

    def __len__(self) -> int:
        return len(self._held)

    def __contains__(self, material_id: str) -> bool:
        return material_id in self._held

    def ids(self) -> list[str]:
        with self._lock:
            return list(self._held)

    def nbytes(self) -> int:
        with self._lock:
            return sum(e.held_bytes for e in self._held.values())

    def touch(self, material_id: str) -> None:
        """Count a use: the material becomes the most recently used."""
        with self._lock:
            if material_id in self._held:
                self._held.move_to_end(material_id)

    def hold(self, entry: Entry) -> None:
        """Hold a built entry as the most recently used (its ``nbytes`` measured now) and
        keep the budget; also after an entry's memory grew (e.g. its sampler was built).
        An entry unloaded meanwhile stays unloaded."""
        if entry.brdf is None:
            return
        entry.nbytes = estimate_nbytes(entry.brdf)
        with self._lock:
            self._held[entry.id] = entry
            self._held.move_to_end(entry.id)
            self._evict(keep=entry.id)

    def drop(self, entry: Entry) -> None:
        """Unload an entry (deleted, or about to be rebuilt); another entry held under its
        id (a newer generation) stays."""
        with self._lock:
            if self._held.get(entry.id) is entry:
                del self._held[entry.id]
            entry.unload()
            self._changed(0)

    def _evict(self, keep: str) -> None:
        total = sum(e.held_bytes for e in self._held.values())
        evicted = 0
        for victim in list(self._held.values()):
            if total <= self.budget_bytes:
                break
            if victim.id == keep:
                continue
            total -= victim.held_bytes
            del self._held[victim.id]
            victim.unload()
            evicted += 1
        self.evictions += evicted
        self._changed(evicted)

    def _changed(self, evicted: int) -> None:
        if self.on_change is not None:
            self.on_change(len(self._held), sum(e.held_bytes for e in self._held.values()), evicted)

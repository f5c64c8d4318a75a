"""The in-memory cache of built materials under a memory budget (``BRDF_CACHE_MB``).

Built BRDFs are held in least-recently-used order; when their estimated memory (numpy
arrays reachable from the BRDF, plus exported table files kept for the table route) exceeds
the budget, the least recently used are unloaded, to be rebuilt on their next use. The
material just built or used is never the one evicted, so a single material larger than the
budget still answers. Each worker process has a cache of its own.

This is the one cache of built tables and samplers in a worker: what a BRDF builds lazily
(a table's sampling structure on its first ``sample``, a neural fit's baked table) is
reachable from it and counted when the entry is measured again, at its 1st, 2nd, 4th, ...
uses and then every :data:`REMEASURE_EVERY` (walking a BRDF's attributes costs tens of
microseconds, too much for every query). Exported table files (:meth:`MemoryCache.keep_table`)
are kept with their material, at most :data:`TABLES_PER_ENTRY` each, and counted as it is;
keeping one evicts what the budget needs. The layers below keep nothing of their own
beyond small, byte-bounded caches (``brdf.tabulate``: bakes are shared only while a
material holds them).
"""

from __future__ import annotations

import os
import threading
from collections import OrderedDict
from typing import Callable

from brdf.tabulate.memory import held_bytes as estimate_nbytes

from .entries import Entry


def brdf_nbytes(brdf) -> int:
    """What a built BRDF holds: its numpy arrays (:func:`estimate_nbytes`), plus, for one
    that runs an onnxruntime session, the size of its .onnx file (the runtime's copy of the
    weights lies outside numpy; the file's size is a lower bound of it)."""
    nbytes = estimate_nbytes(brdf)
    session, path = getattr(brdf, "session", None), getattr(brdf, "path", None)
    if type(session).__module__.startswith("onnxruntime") and isinstance(path, str):
        try:
            nbytes += os.path.getsize(path)
        except OSError:
            pass
    return nbytes


#: after its first 64 uses, a held entry is measured again every this many uses
REMEASURE_EVERY = 64
#: exported table files kept per material (the least recently used goes first)
TABLES_PER_ENTRY = 4


class MemoryCache:
    """Loaded entries in least-recently-used order, kept within ``budget_bytes``."""

    def __init__(self, budget_bytes: float):
        self.budget_bytes = float(budget_bytes)
        self.evictions = 0
        #: called as ``on_change(loaded, nbytes, evicted)`` after every change (the metrics)
        self.on_change: Callable[[int, int, int], None] | None = None
        self._held: OrderedDict[str, Entry] = OrderedDict()
        self._uses: dict[str, int] = {}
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
        """Count a use: the material becomes the most recently used; at its 1st, 2nd, 4th,
        ... uses, then every :data:`REMEASURE_EVERY`, its memory is measured again (what it
        built since counts) and the budget kept."""
        with self._lock:
            entry = self._held.get(material_id)
            if entry is None:
                return
            self._held.move_to_end(material_id)
            uses = self._uses[material_id] = self._uses.get(material_id, 0) + 1
        if uses & (uses - 1) and uses % REMEASURE_EVERY:
            return
        brdf = entry.brdf
        nbytes = brdf_nbytes(brdf)  # outside the lock: other threads go on meanwhile
        with self._lock:
            if self._held.get(material_id) is entry and entry.brdf is brdf and nbytes != entry.nbytes:
                entry.nbytes = nbytes
                self._evict(keep=material_id)

    def table(self, entry: Entry, key) -> bytes | None:
        """The exported table file kept with ``entry`` under ``key`` (now its most recently
        used), or ``None``."""
        with self._lock:
            data = entry.tables.pop(key, None)
            if data is not None:
                entry.tables[key] = data
            return data

    def keep_table(self, entry: Entry, key, data: bytes, built) -> bool:
        """Keep an exported table file with ``entry`` while it is held with the BRDF
        ``built`` (the one the file was made from), at most :data:`TABLES_PER_ENTRY` of
        them; then keep the budget: other materials are evicted first, then the entry's
        older files, and a file that alone would pass the budget is not kept. True if kept."""
        with self._lock:
            if self._held.get(entry.id) is not entry or entry.brdf is not built:
                return False
            entry.tables.pop(key, None)
            entry.tables[key] = data
            while len(entry.tables) > TABLES_PER_ENTRY:
                del entry.tables[next(iter(entry.tables))]
            self._held.move_to_end(entry.id)
            self._evict(keep=entry.id)
            over = sum(e.held_bytes for e in self._held.values()) - self.budget_bytes
            while over > 0 and entry.tables:
                oldest = next(iter(entry.tables))
                over -= len(entry.tables.pop(oldest))
            self._changed(0)
            return key in entry.tables

    def hold(self, entry: Entry) -> None:
        """Hold a built entry as the most recently used (its ``nbytes`` measured now) and
        keep the budget; also after an entry's memory grew (e.g. its sampler was built).
        An entry unloaded meanwhile stays unloaded."""
        if entry.brdf is None:
            return
        entry.nbytes = brdf_nbytes(entry.brdf)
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
                self._uses.pop(entry.id, None)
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
            self._uses.pop(victim.id, None)
            victim.unload()
            evicted += 1
        self.evictions += evicted
        self._changed(evicted)

    def _changed(self, evicted: int) -> None:
        if self.on_change is not None:
            self.on_change(len(self._held), sum(e.held_bytes for e in self._held.values()), evicted)

"""Bytes a built representation holds, for memory budgets and the chooser's ``memory`` cost."""

from __future__ import annotations

import numpy as np


def held_bytes(obj, _seen=None, _depth=0) -> int:
    """Bytes held in numpy arrays (and bytes objects) reachable from ``obj`` through its
    attributes and containers, each array's memory counted once (a view of an array already
    counted adds nothing)."""
    seen = set() if _seen is None else _seen
    if id(obj) in seen or _depth > 6:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj if obj.base is None else obj.base
        if obj is not base and id(base) in seen:
            return 0
        return int(obj.nbytes)
    if isinstance(obj, (bytes, bytearray)):
        return len(obj)
    # list(...) copies at once: another thread may be adding a lazily built structure
    if isinstance(obj, dict):
        return sum(held_bytes(v, seen, _depth + 1) for v in list(obj.values()))
    if isinstance(obj, (list, tuple, set)):
        return sum(held_bytes(v, seen, _depth + 1) for v in list(obj))
    attrs = getattr(obj, "__dict__", None)
    if attrs is not None and not isinstance(obj, type):
        return sum(held_bytes(v, seen, _depth + 1) for v in list(attrs.values()))
    return 0

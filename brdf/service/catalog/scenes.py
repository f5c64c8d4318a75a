"""Scene preparation: build exactly the materials a render names, with the channels it asks
for, and what its operations use (``POST /v1/scenes``, ``BRDF_SCENE`` at start-up).

A scene with wavelengths rebuilds each named material with one channel per wavelength (its
spec's innermost ``source`` gets them); materials it does not name are left as they are.
"""

from __future__ import annotations

import json
import time

from .. import compute


def with_wavelengths(spec: dict, wavelengths) -> dict:
    """A copy of the spec answering one channel per wavelength (``None``: its own channels)."""
    spec = json.loads(json.dumps(spec))
    if wavelengths is None:
        return spec
    inner = spec
    while isinstance(inner.get("source"), dict):
        inner = inner["source"]
    inner["wavelengths"] = [float(w) for w in wavelengths]
    return spec


def prepare_scene(catalog, ids, needs, wavelengths=None) -> dict:
    """Build the named materials of ``catalog`` (with ``wavelengths`` channels, if given)
    and what ``needs`` uses of them (:func:`brdf.service.compute.prepare`); report time and
    memory. Every id is looked up before any work starts (``MaterialNotFound``)."""
    ids = list(dict.fromkeys(ids))
    for material_id in ids:
        catalog.entry(material_id)
    t0 = time.perf_counter()
    reports = []
    for material_id in ids:
        t1 = time.perf_counter()
        catalog.set_wavelengths(material_id, wavelengths)
        brdf = catalog.brdf(material_id)
        load_s = time.perf_counter() - t1
        prepare_s = compute.prepare(brdf, needs)
        entry = catalog.entry(material_id)
        catalog.cache.hold(entry)  # what the preparation built counts against the budget
        reports.append({"id": material_id, "channels": int(brdf.channels), "needs": list(needs),
                        "load_seconds": load_s, "prepare_seconds": prepare_s,
                        "memory_bytes": entry.held_bytes})
    return {"materials": reports, "seconds": time.perf_counter() - t0,
            "memory_bytes": catalog.cache.nbytes(), "loaded": catalog.cache.ids()}

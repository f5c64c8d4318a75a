"""Scene preparation: build exactly the materials a render names, with the channels it asks
for, and what its operations use (``POST /v1/scenes``, ``BRDF_SCENE`` at start-up).

Materials are shared by every client, so a scene sent over the API never changes what an
id answers. A scene whose channels (wavelengths) differ from a material's own gets a
*derived* material instead, answering one channel per wavelength under an id of its own::

    <id>.nm<C>-<h>      e.g.  gold.nm4-3f9a1c2b7d0e

``C`` is the number of wavelengths and ``h`` the first 12 hex digits of the SHA-256 of the
base id, its spec and the wavelengths (:func:`derived_id`), so the same scene on the same
catalog always gets the same id, and a base material re-created with another spec gets
another one. The base id is shortened when the whole would exceed the 64 characters of an
id. Ids of this form are reserved: no material can be created with one. A derived material
answers every query route and ``GET /v1/materials/{id}`` but is not listed by
``GET /v1/materials`` (it belongs to the scenes that asked for it).

A derived material is built from the base's spec with the wavelengths given to its
innermost ``source`` (:func:`with_wavelengths`), held in the catalog's memory cache under
``BRDF_CACHE_MB`` and evicted like any other (rebuilt on its next use). At most
:data:`MAX_DERIVED` derived records are kept (the least recently prepared are forgotten:
their ids answer 404 until a scene asks for them again), and a derived material is
forgotten with its base. A scene asks for at most :data:`MAX_SCENE_WAVELENGTHS`
wavelengths.

With a data folder (``BRDF_DATA_DIR``) the records are shared by the workers: each is a
small JSON file ``derived/<hash of the id>.json`` holding the base id and the wavelengths
(written atomically, the service's user only; at most :data:`MAX_DERIVED` files, the
oldest removed), so a derived id prepared by one worker answers on every worker. A worker
reading a record recomputes the id from the base's current spec and ignores a record that
does not match it.

A scene with an error budget (``max_error``, scene-wide or per material, and ``optimize``)
gets derived materials the same way, whose spec is ``{"model": "auto", "source": <the
base's spec, with the scene's wavelengths if any>, "max_error": x, "optimize": o}``
(:mod:`brdf.tabulate.choose`), under ids ``<id>.auto-<h>`` (or ``<id>.nm<C>.auto-<h>``
with wavelengths), the hash also covering the budget and ``optimize``. The choice is made
once (measured on independent pairs, at 95 % confidence) and stored in the ``choices``
folder of the data folder, so a second start of the same scene builds only the chosen
representation, and a scene prepared again in the same worker builds nothing. With a
data folder (``BRDF_DATA_DIR``) that folder is the chooser's for every material this
worker resolves (an ``auto`` material created over the API too).

A start-up scene (``BRDF_SCENE``) is the operator's configuration: it sets the catalog
materials' own channels (``in_place``), so ``gold`` itself answers with its wavelengths.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import threading
import time
from collections import OrderedDict
from pathlib import Path

from brdf.tabulate import choose

from .. import compute
from ..codec import BatchTooLarge
from .entries import Conflict, Entry

#: most wavelengths a scene may ask for: the channels a spectral table may hold in an OpenEXR
#: file (``brdf.tabulate.limits.EXR_MAX_CHANNELS``), so a derived material can be exported
#: with ``GET /v1/materials/{id}/table`` and uploaded again
MAX_SCENE_WAVELENGTHS = 64
#: derived materials one worker remembers (least recently prepared forgotten first)
MAX_DERIVED = 1024
_HASH_DIGITS = 12
DERIVED_PATTERN = rf"(?:\.nm[0-9]{{1,3}}(?:\.auto)?|\.auto)-[0-9a-f]{{{_HASH_DIGITS}}}"
_DERIVED_RE = re.compile(DERIVED_PATTERN + r"\Z")
_ID_MAX = 64
#: a temporary record older than this (seconds) was left by a killed worker
_STALE_TMP_S = 60.0
log = logging.getLogger("brdf.service")


class DerivedMaterialTooLarge(BatchTooLarge):
    """A derived material whose estimated memory exceeds the cache budget (answered 413,
    like every request over a size limit)."""


def derived_id(base_id: str, base_spec: dict, wavelengths, budget: dict | None = None) -> str:
    """The id of ``base_id`` (with spec ``base_spec``) answering one channel per wavelength
    (``None``: its own channels) and, with a ``budget`` ({"max_error", "optimize"}), in the
    representation chosen for it."""
    w = None if wavelengths is None else [float(x) for x in wavelengths]
    key = json.dumps([base_id, base_spec, w] + ([] if budget is None else [check_budget(budget)]),
                     sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha256(key.encode()).hexdigest()[:_HASH_DIGITS]
    suffix = ("" if w is None else f".nm{len(w)}") + ("" if budget is None else ".auto") + f"-{digest}"
    return base_id[:_ID_MAX - len(suffix)] + suffix


def check_budget(budget: dict) -> dict:
    """``{"max_error": x, "optimize": o}`` checked (``ValueError`` as for an auto spec)."""
    request = choose.check_auto_spec({"model": "auto", "source": {"model": "lambert"}, **budget})
    return {"max_error": request["max_error"], "optimize": request["optimize"]}


def budget_spec(spec: dict, budget: dict | None) -> dict:
    """The spec answering ``spec`` within ``budget`` (an auto spec; one already auto gets
    the scene's budget instead of its own); ``spec`` itself without a budget."""
    if budget is None:
        return spec
    budget = check_budget(budget)
    if spec.get("model") == "auto":
        return {**spec, **budget}
    return {"model": "auto", "source": spec, **budget}


def is_derived_id(material_id: str) -> bool:
    """Whether an id has the reserved form of a derived material (``<id>.nm<C>-<hash>``)."""
    return bool(_DERIVED_RE.search(material_id))


def spec_wavelengths(spec: dict) -> list[float] | None:
    """The wavelengths of a spec's innermost ``source`` (``None``: its own RGB channels)."""
    inner = spec
    while isinstance(inner.get("source"), dict):
        inner = inner["source"]
    w = inner.get("wavelengths")
    return None if w is None else [float(x) for x in w]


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


class DerivedMaterials:
    """The derived materials of one catalog: id -> (entry, base id, base spec), at most
    ``limit``, in least-recently-prepared order; with a ``folder``, their records shared
    with the other workers using it."""

    def __init__(self, limit: int = MAX_DERIVED, folder: Path | None = None):
        self.limit = limit
        self.folder = None if folder is None else Path(folder)
        if self.folder is not None:  # the data folder's choices serve every worker using it
            choose.set_default_cache_dir(self.choices)
        self._items: OrderedDict[str, tuple[Entry, str, dict]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._items)

    @property
    def choices(self) -> Path | None:
        """The folder of stored choices beside the records (``None`` without a data folder)."""
        return None if self.folder is None else self.folder.parent / "choices"

    def get(self, material_id: str) -> tuple[Entry, str, dict] | None:
        with self._lock:
            return self._items.get(material_id)

    def add(self, base: Entry, wavelengths, share: bool = True,
            budget: dict | None = None) -> tuple[Entry, list[Entry]]:
        """The derived entry of ``base`` for ``wavelengths`` and ``budget`` (the one held, if
        any) and the entries forgotten to stay within the limit (to be unloaded by the
        caller); ``share``: write (or refresh) its record for the other workers."""
        material_id = derived_id(base.id, base.spec, wavelengths, budget)
        spec = budget_spec(with_wavelengths(base.spec, wavelengths), budget)
        forgotten = []
        with self._lock:
            held = self._items.get(material_id)
            if held is not None:
                if held[0].spec != spec:  # a hash collision: never answer with another spec
                    raise Conflict(f"derived material {material_id!r} exists with other wavelengths")
                self._items.move_to_end(material_id)
                entry = held[0]
            else:
                description = " ".join(
                    [base.id] + ([] if wavelengths is None else [f"with {len(wavelengths)} wavelengths"])
                    + ([] if budget is None else [f"within E {check_budget(budget)['max_error']:g}, optimized for "
                                                  f"{check_budget(budget)['optimize']}"])
                    + ["(a scene's derived material)"])
                entry = Entry(material_id, spec, description, "scene")
                self._items[material_id] = (entry, base.id, base.spec)
                while len(self._items) > self.limit:
                    forgotten.append(self._items.popitem(last=False)[1][0])
        if share and self.folder is not None:
            self._write(material_id, base.id, wavelengths, budget)
        return entry, forgotten

    # -- records shared through the data folder -----------------------------------------
    def _record(self, material_id: str) -> Path:
        return self.folder / (hashlib.sha256(material_id.encode()).hexdigest()[:40] + ".json")

    def read(self, material_id: str) -> tuple[str, list[float] | None, dict | None] | None:
        """(base id, wavelengths, budget) of the shared record of a derived id, if a worker
        wrote one."""
        if self.folder is None or not is_derived_id(material_id):
            return None
        try:
            rec = json.loads(self._record(material_id).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(rec, dict) or rec.get("id") != material_id or not isinstance(rec.get("base"), str):
            return None
        w, budget = rec.get("wavelengths"), rec.get("budget")
        if budget is not None:
            try:
                budget = check_budget(budget) if isinstance(budget, dict) else None
            except ValueError:
                return None
            if budget is None:
                return None
        if w is None and budget is not None:
            return rec["base"], None, budget
        if (not isinstance(w, list) or not 1 <= len(w) <= MAX_SCENE_WAVELENGTHS
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w)):
            return None
        return rec["base"], [float(x) for x in w], budget

    def _write(self, material_id: str, base_id: str, wavelengths, budget: dict | None = None) -> None:
        """Write the record atomically (a reader sees all of it or none), or refresh its
        time if it exists; keep at most ``limit`` records. A failure is logged: the derived
        material still answers on this worker."""
        path = self._record(material_id)
        try:
            if path.exists():
                os.utime(path)
                return
            self.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            tmp = self.folder / f".{path.stem}.{os.getpid()}.{threading.get_ident()}.tmp"
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                record = {"id": material_id, "base": base_id,
                          "wavelengths": None if wavelengths is None else [float(w) for w in wavelengths]}
                if budget is not None:
                    record["budget"] = check_budget(budget)
                json.dump(record, f)
            os.replace(tmp, path)
            self._trim()
        except OSError as e:
            log.warning("derived material %s: record not shared with the other workers (%s)", material_id,
                        e.strerror or e)

    def _trim(self) -> None:
        now = time.time()
        records = []
        with os.scandir(self.folder) as it:
            for item in it:
                try:
                    mtime = item.stat().st_mtime
                except OSError:
                    continue
                if item.name.endswith(".json"):
                    records.append((mtime, item.path))
                elif item.name.endswith(".tmp") and now - mtime > _STALE_TMP_S:
                    Path(item.path).unlink(missing_ok=True)
        records.sort()
        for _, path in records[:max(len(records) - self.limit, 0)]:
            Path(path).unlink(missing_ok=True)

    def discard(self, material_id: str) -> Entry | None:
        with self._lock:
            held = self._items.pop(material_id, None)
            return None if held is None else held[0]

    def of_base(self, base_id: str) -> list[str]:
        with self._lock:
            return [k for k, (_, b, _) in self._items.items() if b == base_id]


def prepare_scene(catalog, ids, needs, wavelengths=None, in_place: bool = False, budgets=None,
                  cache_dir=None) -> dict:
    """Build the named materials of ``catalog`` with ``wavelengths`` channels (``None``: their
    own) and what ``needs`` uses of them (:func:`brdf.service.compute.prepare`); report the
    id answering each (a derived one where the channels differ or a budget is given; the
    named one with ``in_place``, which sets the catalog material's own channels), time and
    memory.

    ``budgets``: ``{id: {"max_error": x, "optimize": o}}`` for the materials to answer in
    the representation chosen within that budget (:mod:`brdf.tabulate.choose`; always a
    derived material, with ``in_place`` too: its id is logged), their choices stored in ``cache_dir`` (default: the data folder's
    ``choices``, else the chooser's default); the report says per material what was
    chosen, its E and bytes, and the time spent choosing.

    Every id is looked up before any work starts (``MaterialNotFound``).
    """
    ids = list(dict.fromkeys(ids))
    if wavelengths is not None and len(wavelengths) > MAX_SCENE_WAVELENGTHS:
        raise ValueError(f"channels: {len(wavelengths)} wavelengths; a scene may ask for at most "
                         f"{MAX_SCENE_WAVELENGTHS}")
    budgets = {k: check_budget(v) for k, v in (budgets or {}).items()}
    unnamed = sorted(set(budgets) - set(ids))
    if unnamed:
        raise ValueError(f"budgets: for materials the scene does not name: {unnamed}")
    for material_id in ids:
        catalog.entry(material_id)
    if cache_dir is None:
        cache_dir = catalog.derived.choices
    t0 = time.perf_counter()
    reports = []
    for material_id in ids:
        t1 = time.perf_counter()
        budget = budgets.get(material_id)
        choice, keep, choose_s = None, None, 0.0
        if budget is not None:
            answering = catalog.derive(material_id, wavelengths, budget)
            t2 = time.perf_counter()
            # the chosen representation is kept while the catalog builds it (a bake is shared)
            record, keep = choose.choice_and_representation(catalog.entry(answering).spec, cache_dir)
            choose_s = time.perf_counter() - t2
            choice = choose.summary(record)
            if in_place:  # a start-up scene: the operator learns the id from the log
                log.info("scene: %s within E %g answers as %s (%s)", material_id, budget["max_error"], answering,
                         choice["representation"])
        elif in_place:
            catalog.set_wavelengths(material_id, wavelengths)
            answering = material_id
        else:
            answering = catalog.derive(material_id, wavelengths)
        brdf = catalog.brdf(answering)
        del keep
        load_s = time.perf_counter() - t1 - choose_s
        prepare_s = compute.prepare(brdf, needs)
        entry = catalog.entry(answering)
        catalog.cache.hold(entry)  # what the preparation built counts against the budget
        reports.append({"id": answering, "base": material_id, "derived": answering != material_id,
                        "channels": int(brdf.channels), "needs": list(needs),
                        "load_seconds": load_s, "prepare_seconds": prepare_s,
                        "choose_seconds": choose_s, "memory_bytes": entry.held_bytes, "choice": choice})
    return {"materials": reports, "seconds": time.perf_counter() - t0,
            "memory_bytes": catalog.cache.nbytes(), "loaded": catalog.cache.ids()}

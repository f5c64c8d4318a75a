"""The catalog: id -> material, built lazily, with the writes and statistics of the API.

Entries come from the built-in catalog (package data ``service/data/catalog.json``), an
optional catalog file (JSON or TOML; an entry with a built-in id replaces it) and the API
(``POST /v1/materials``, kept in the :mod:`store <brdf.service.catalog.store>` shared by the
workers). Nothing is built until first used or prepared by a :mod:`scene
<brdf.service.catalog.scenes>`; built materials live in the :mod:`cache
<brdf.service.catalog.cache>` under its memory budget.
"""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path

import numpy as np

from brdf import models
from brdf.tabulate import choose

from . import scenes
from .cache import MemoryCache
from .entries import (WRITTEN, Conflict, Entry, MaterialExists, MaterialNotFound, MaterialReadOnly, builtin_entries,
                      check_description, check_id, check_request_spec, parse_entries, read_document)
from .store import SharedStore

#: outgoing polar angles (degrees) at which a material's statistics report its albedo
ALBEDO_THETA_O = (0.0, 30.0, 60.0, 80.0)
ALBEDO_SAMPLES = 4096


class Catalog:
    """Thread-safe material lookup with lazy building, a memory budget and, with a
    ``store`` folder, materials created by any worker using that folder.

    Catalog materials (built-in or from the catalog file) are configuration: they cannot be
    deleted over the API.
    """

    def __init__(self, entries=(), budget_bytes: float = 2048 * 2**20, store: Path | None = None):
        self.cache = MemoryCache(budget_bytes)
        self.store = None if store is None else SharedStore(store)
        self._entries: dict[str, Entry] = {}
        self._lock = threading.RLock()
        # materials of API scenes (see scenes), their records shared beside the store's
        self.derived = scenes.DerivedMaterials(folder=None if store is None else Path(store).parent / "derived")
        for item in entries:
            self._entries[item["id"]] = Entry(item["id"], item["spec"], item.get("description", ""),
                                              item.get("origin", "builtin"))

    @classmethod
    def from_settings(cls, settings) -> "Catalog":
        entries = []
        if settings.builtin:
            entries += builtin_entries()
        if settings.catalog:
            extra = parse_entries(read_document(settings.catalog), str(settings.catalog))
            by_id = {e["id"]: e for e in entries}
            for e in extra:
                by_id[e["id"]] = {**e, "origin": "file"}
            entries = list(by_id.values())
        store = Path(settings.data_dir) / "materials" if settings.data_dir else None
        return cls(entries, settings.cache_mb * 2**20, store)

    # -- lookup ---------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, material_id) -> bool:
        try:
            self.entry(material_id)
        except MaterialNotFound:
            return False
        return True

    def entry(self, material_id: str) -> Entry:
        """The material of that id (``MaterialNotFound`` if none). With a store, a material
        created over the API is checked against its record on every lookup: one that
        another worker deleted is forgotten, one it deleted and re-created (another
        generation) is replaced by the new one."""
        entry = self._entries.get(material_id)
        if self.store is not None and (entry is None or entry.origin in WRITTEN):
            generation = self.store.generation(material_id)
            if generation is None:
                if entry is not None:
                    self._forget(entry)  # deleted by another worker
                entry = None
            elif entry is None or entry.generation != generation:
                entry = self._adopt(self.store.read(material_id))  # created, or re-created, elsewhere
        if entry is None:
            entry = self._derived_entry(material_id)
        if entry is None:
            raise MaterialNotFound(material_id)
        return entry

    def list(self) -> list[dict]:
        if self.store is not None:
            for found in self.store.entries():
                self._adopt(found)
            for entry in [e for e in self._entries.values() if e.origin in WRITTEN]:
                try:
                    self.entry(entry.id)  # forgets it if another worker deleted it
                except MaterialNotFound:
                    pass
        with self._lock:
            return [e.summary() for e in self._entries.values()]

    def _adopt(self, found: Entry | None) -> Entry | None:
        """The entry of a record read from the store: the one held already if it is of the
        same generation (or a catalog material, which the store cannot replace), else
        ``found``, replacing (and unloading) an older generation."""
        if found is None:
            return None
        with self._lock:
            held = self._entries.get(found.id)
            if held is not None and (held.origin not in WRITTEN or held.generation == found.generation):
                return held
            if held is not None:
                self.cache.drop(held)
            self._entries[found.id] = found
            return found

    def _forget(self, entry: Entry) -> None:
        """Drop ``entry`` (deleted) and what it built; a newer entry of its id is kept."""
        with self._lock:
            if self._entries.get(entry.id) is entry:
                del self._entries[entry.id]
            self.cache.drop(entry)

    # -- building -------------------------------------------------------------------
    def brdf(self, material_id: str):
        """The built BRDF of a material, building it on first use (blocking).

        A material deleted or replaced while it was being built still answers the request
        that built it (which overlapped the delete), and is unloaded at once after."""
        entry = self.entry(material_id)
        brdf = entry.brdf
        if brdf is None:
            with entry.lock:
                if entry.brdf is None:
                    self._build(entry)
                brdf = entry.brdf
            if self._entries.get(material_id) is not entry and entry.origin in WRITTEN:
                self._forget(entry)
        self.cache.touch(material_id)
        return brdf

    def _build(self, entry: Entry, hold: bool = True) -> None:
        """Build ``entry``'s BRDF (blocking: callers are worker threads, never the event
        loop). What the BRDF records of its spec and source names files by
        :meth:`file_names`, not paths (a table exported from it carries them), and so do
        the errors."""
        spec = entry.active_spec or entry.spec
        names = self.file_names(entry)
        t0 = time.perf_counter()
        try:
            brdf = models.from_spec(spec)
        except (ValueError, OSError) as e:
            raise ValueError(f"material {entry.id!r}: {without_paths(str(e), names)}") from None
        if names:
            if isinstance(getattr(brdf, "spec", None), dict):
                brdf.spec = public_spec(brdf.spec, names)
            source = getattr(brdf, "__dict__", {}).get("source")
            if isinstance(source, dict) and isinstance(source.get("file"), str):
                shown = next((v["name"] for k, v in names.items() if Path(k).name == source["file"]), None)
                if shown is not None:
                    brdf.source = {**source, "file": shown}
        entry.load_s = time.perf_counter() - t0
        entry.stats = None
        entry.brdf = brdf
        if hold:
            self.cache.hold(entry)

    def set_wavelengths(self, material_id: str, wavelengths) -> bool:
        """Make the material itself answer with one channel per wavelength (``None``: the
        spec's own); True if changed. Every client sees the change: only start-up scenes
        (operator configuration) do this, API scenes get :meth:`derive`d materials."""
        entry = self.entry(material_id)
        target = scenes.with_wavelengths(entry.spec, wavelengths) if wavelengths is not None else None
        with entry.lock:
            if (entry.active_spec or None) == target:
                return False
            old = entry.active_spec
            entry.active_spec = target
            self.cache.drop(entry)
            try:
                self._build(entry)
            except ValueError:
                entry.active_spec = old
                raise
        return True

    def derive(self, material_id: str, wavelengths, budget: dict | None = None) -> str:
        """The id answering ``material_id`` with one channel per wavelength, without changing
        what ``material_id`` answers: itself when its channels are these already (or
        ``wavelengths`` is ``None``), else a derived material (:mod:`.scenes`), made on first
        use. A derived id names its base material's spec, so naming one derives from its base.
        A ``budget`` ({"max_error", "optimize"}) always gets a derived material (:mod:`.scenes`).

        Raises ``DerivedMaterialTooLarge`` when the derived material would hold more than the
        cache budget (estimated from the built base, per channel), ``Conflict`` when a
        catalog material has the derived id.
        """
        named = self.entry(material_id)  # a derived id another worker prepared is read here
        if wavelengths is None and budget is None:
            return material_id
        held = self.derived.get(material_id)
        base = self.entry(held[1]) if held is not None else named
        own = wavelengths is None or scenes.spec_wavelengths(base.active_spec or base.spec) == [
            float(w) for w in wavelengths]
        if own and budget is None:
            return base.id
        base_channels = max(int(self.brdf(base.id).channels), 1)
        estimate = 0 if own else base.nbytes * len(wavelengths) / base_channels
        if estimate > self.cache.budget_bytes:
            raise scenes.DerivedMaterialTooLarge(
                f"material {base.id!r} with {len(wavelengths)} wavelengths would hold about {estimate / 2**20:.0f} MiB, "
                f"more than the cache budget of {self.cache.budget_bytes / 2**20:.0f} MiB (BRDF_CACHE_MB)")
        name = scenes.derived_id(base.id, base.spec, wavelengths, budget)
        if name in self._entries or (self.store is not None and self.store.exists(name)):
            raise Conflict(f"material {name!r} exists in the catalog: cannot derive {base.id!r} under that id")
        entry, forgotten = self.derived.add(base, wavelengths, budget=budget)
        for old in forgotten:
            self.cache.drop(old)
        return entry.id

    def unchosen(self, budgets: dict, wavelengths=None) -> list[str]:
        """The ids of ``budgets`` ({id: {"max_error", "optimize"}}) whose choice within that
        budget is not stored yet: preparing them would measure candidates, bake tables and
        maybe fit models, and store the choice for every client (:mod:`.scenes`)."""
        out = []
        for material_id, budget in budgets.items():
            held = self.derived.get(material_id)
            base = self.entry(held[1]) if held is not None else self.entry(material_id)
            spec = scenes.budget_spec(scenes.with_wavelengths(base.spec, wavelengths), budget)
            if not choose.is_chosen(spec):
                out.append(material_id)
        return out

    def _derived_entry(self, material_id: str) -> Entry | None:
        """The derived material of that id, while its base exists with the spec it was
        derived from (a base deleted or re-created takes its derived materials with it)."""
        held = self.derived.get(material_id)
        if held is None:
            return self._shared_derived(material_id)
        entry, base_id, base_spec = held
        try:
            current = self.entry(base_id).spec
        except MaterialNotFound:
            current = None
        if current != base_spec:
            self.derived.discard(material_id)
            self.cache.drop(entry)
            return None
        return entry

    def _shared_derived(self, material_id: str) -> Entry | None:
        """A derived material another worker prepared (its shared record), if its id is
        still the one of its base's current spec and wavelengths."""
        found = self.derived.read(material_id)
        if found is None:
            return None
        base_id, wavelengths, budget = found
        try:
            base = self.entry(base_id)
        except MaterialNotFound:
            return None
        if scenes.derived_id(base.id, base.spec, wavelengths, budget) != material_id:
            return None
        entry, forgotten = self.derived.add(base, wavelengths, share=False, budget=budget)
        for old in forgotten:
            self.cache.drop(old)
        return entry

    def prepare_scene(self, ids, needs, wavelengths=None, in_place: bool = False, budgets=None) -> dict:
        """:func:`brdf.service.catalog.scenes.prepare_scene` on this catalog (``in_place``:
        set the materials' own channels, for start-up scenes only; ``budgets``: per id)."""
        return scenes.prepare_scene(self, ids, needs, wavelengths, in_place, budgets)

    # -- writes ---------------------------------------------------------------------
    def add(self, material_id: str, spec: dict, description: str = "", origin: str = "api",
            files=(), upload: dict | None = None) -> Entry:
        """Add a material after checking that its spec builds (raises ``ValueError``)."""
        check_id(material_id)
        if scenes.is_derived_id(material_id):
            raise ValueError(f"id: {material_id!r} has the form reserved for scenes' derived materials "
                             "(<id>.nm<C>-<hash>)")
        check_description(description)
        models.registry.parse_spec(spec)
        if origin == "api":
            check_request_spec(spec)
        if material_id in self:
            raise MaterialExists(f"material {material_id!r} exists already")
        entry = Entry(material_id, spec, description, origin, tuple(files), generation=uuid.uuid4().hex,
                      upload=upload)
        with entry.lock:
            self._build(entry, hold=False)
        exists = MaterialExists(f"material {material_id!r} exists already")
        with self._lock:
            held = self._entries.get(material_id)
            # with a store, a created material held here is checked against its record below
            if held is not None and (self.store is None or held.origin not in WRITTEN):
                raise exists
            if self.store is None:
                self._entries[material_id] = entry
                self.cache.hold(entry)
                return entry
        self.store.create(entry)  # MaterialExists if another worker or thread created it first
        with self._lock:
            held = self._entries.get(material_id)
            if held is not None and held is not entry:
                self.cache.drop(held)  # an older generation, or this one adopted meanwhile
            self._entries[material_id] = entry
            self.cache.hold(entry)
        return entry

    def remove(self, material_id: str) -> None:
        """Delete a material created over the API (catalog materials are refused: 409)."""
        entry = self.entry(material_id)
        if entry.origin not in WRITTEN:
            raise MaterialReadOnly(f"material {material_id!r} comes from the catalog and cannot be deleted; "
                                   "change the catalog file instead")
        if self.store is not None:
            try:  # exactly the generation looked up: not one another worker made meanwhile
                self.store.delete(material_id, entry.generation)
            finally:
                self._forget(entry)
            return
        with self._lock:
            if self._entries.get(material_id) is not entry:
                raise MaterialNotFound(material_id)  # another thread deleted it first
            self._forget(entry)
        for path in entry.files:
            Path(path).unlink(missing_ok=True)

    # -- statistics -----------------------------------------------------------------
    def file_names(self, entry: Entry) -> dict[str, dict]:
        """What answers show instead of each file an entry's specs name, by path: the
        upload record of an uploaded material (of its base, for a scene's derived
        material), else the file's name without its folders."""
        owner = entry
        held = self.derived.get(entry.id)
        if held is not None:
            owner = self._entries.get(held[1], entry)
        names = {}
        for spec in (entry.spec, entry.active_spec):
            for path in spec_paths(spec):
                names[path] = {"name": Path(path).name}
        for path in owner.files:
            if owner.upload is not None:
                names[str(path)] = dict(owner.upload)
        return names

    def details(self, material_id: str) -> dict:
        """Summary, spec and statistics (builds the material; albedo is estimated once).
        The specs show no server path: a file is shown by :meth:`file_names`, as
        ``{"file": {"name": ..., ...}}`` in place of its ``path``."""
        brdf = self.brdf(material_id)
        entry = self.entry(material_id)
        if entry.stats is None:
            theta = np.radians(ALBEDO_THETA_O)
            wo = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
            albedo = brdf.albedo(wo, n=ALBEDO_SAMPLES, seed=0)
            entry.stats = {
                "albedo": [{"theta_o_deg": t, "value": a.tolist()} for t, a in zip(ALBEDO_THETA_O, albedo)],
                "table_shape": table_shape(brdf),
                "energy_conserving": bool(getattr(brdf, "energy_conserving", True)),
            }
        names = self.file_names(entry)
        return {**entry.summary(), "spec": public_spec(entry.spec, names),
                "active_spec": None if entry.active_spec is None else public_spec(entry.active_spec, names),
                "origin": entry.origin,
                "statistics": {**entry.stats, "memory_bytes": entry.held_bytes,
                               "load_seconds": entry.load_s}}


def spec_paths(spec) -> list[str]:
    """Every ``path`` (a file of the server) named in a spec, nested specs included."""
    if isinstance(spec, dict):
        own = [spec["path"]] if isinstance(spec.get("path"), str) else []
        return own + [p for k, v in spec.items() if k != "path" for p in spec_paths(v)]
    if isinstance(spec, list):
        return [p for v in spec for p in spec_paths(v)]
    return []


def public_spec(spec, names: dict[str, dict]):
    """A copy of ``spec`` with every ``"path": P`` replaced by ``"file": names[P]`` (or the
    file's name without its folders): what an answer may show."""
    if isinstance(spec, dict):
        out = {}
        for key, value in spec.items():
            if key == "path" and isinstance(value, str):
                out["file"] = dict(names.get(value) or {"name": Path(value).name})
            else:
                out[key] = public_spec(value, names)
        return out
    if isinstance(spec, list):
        return [public_spec(v, names) for v in spec]
    return spec


def without_paths(text: str, names: dict[str, dict]) -> str:
    """``text`` with each path of ``names`` replaced by its shown name (longest first)."""
    for path in sorted(names, key=len, reverse=True):
        text = text.replace(path, names[path]["name"])
    return text


def table_shape(brdf) -> list[int] | None:
    """The (theta_h, theta_d, phi_d) resolution of a tabulated BRDF, else ``None``."""
    for obj in (brdf, getattr(brdf, "table", None)):
        shape = getattr(obj, "shape", None)
        if isinstance(shape, tuple) and len(shape) >= 3 and all(isinstance(s, int) for s in shape[:3]):
            return list(shape[:3])
    return None

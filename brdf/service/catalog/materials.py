"""The material catalog: id -> spec + description, built lazily, kept under a memory budget.

Entries come from the built-in catalog (package data ``service/data/catalog.json``), an
optional catalog file (JSON or TOML; an entry with a built-in id replaces it) and the
API (``POST /v1/materials``). Nothing is built until first used (or prepared by a scene);
built BRDFs are kept in least-recently-used order and evicted when their estimated memory
exceeds the budget (``BRDF_CACHE_MB``); an evicted material is rebuilt on its next use.

Catalog file layout (JSON)::

    {"materials": [{"id": "copper", "spec": {"model": ...}, "description": "..."}, ...]}

or a bare list of such entries; TOML uses ``[[materials]]`` tables with the same keys.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import threading
import time
import tomllib
from collections import OrderedDict
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from brdf import models

from . import compute

ID_PATTERN = r"^[A-Za-z0-9._-]{1,64}$"
_ID_RE = re.compile(ID_PATTERN)
#: outgoing polar angles (degrees) at which a material's statistics report its albedo
ALBEDO_THETA_O = (0.0, 30.0, 60.0, 80.0)
ALBEDO_SAMPLES = 4096


class MaterialNotFound(KeyError):
    """No material with this id (answered 404)."""

    def __str__(self) -> str:
        return f"material {self.args[0]!r} not found"


class Conflict(Exception):
    """A write that contradicts the catalog's state (answered 409)."""


class MaterialExists(Conflict):
    """A material with this id exists already."""


class MaterialReadOnly(Conflict):
    """A catalog material (built-in or from the catalog file): not deletable over the API."""


class CatalogFileError(ValueError):
    """A catalog or scene file that cannot be used; the message names the file."""


def check_id(material_id) -> str:
    if not isinstance(material_id, str) or not _ID_RE.match(material_id):
        raise ValueError(f"id: {material_id!r} does not match {ID_PATTERN}")
    return material_id


def check_request_spec(spec, where: str = "spec") -> None:
    """Refuse what a spec sent over HTTP may not do: name server files, or ask for a table
    larger than :data:`brdf.service.compute.MAX_TABLE_CELLS` (``ValueError`` naming the key)."""
    if isinstance(spec, dict):
        for key, value in spec.items():
            if key == "path":
                raise ValueError(f"{where}.path: file paths are not accepted in a request; upload the file instead")
            if key == "shape" and isinstance(value, list) and all(isinstance(v, int) for v in value):
                if int(np.prod(value, dtype=np.float64)) > compute.MAX_TABLE_CELLS:
                    raise ValueError(f"{where}.shape: {value} has more than {compute.MAX_TABLE_CELLS} cells")
            check_request_spec(value, f"{where}.{key}")
    elif isinstance(spec, list):
        for i, value in enumerate(spec):
            check_request_spec(value, f"{where}[{i}]")


def spec_channels(spec: dict) -> int:
    """Output channels a spec will have, read from the spec alone (nothing is built)."""
    while isinstance(spec, dict):
        if "wavelengths" in spec and isinstance(spec["wavelengths"], list):
            return len(spec["wavelengths"])
        spec = spec.get("source")
    return 3


def with_wavelengths(spec: dict, wavelengths) -> dict:
    """The spec answering one channel per wavelength (``None``: its own channels)."""
    spec = json.loads(json.dumps(spec))
    if wavelengths is None:
        return spec
    inner = spec
    while isinstance(inner.get("source"), dict):
        inner = inner["source"]
    inner["wavelengths"] = [float(w) for w in wavelengths]
    return spec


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


@dataclass
class Entry:
    """One material: its spec and, once built, the BRDF and what it costs."""

    id: str
    spec: dict
    description: str = ""
    origin: str = "builtin"
    #: files owned by this material (uploads), deleted with it
    files: tuple[Path, ...] = ()
    #: the spec actually built (differs from ``spec`` when a scene asked for wavelengths)
    active_spec: dict | None = None
    brdf: object | None = None
    nbytes: int = 0
    load_s: float | None = None
    stats: dict | None = None
    tables: dict = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def model(self) -> str:
        return str(self.spec.get("model", ""))

    @property
    def channels(self) -> int:
        if self.brdf is not None:
            return int(self.brdf.channels)
        return spec_channels(self.active_spec or self.spec)

    def summary(self) -> dict:
        return {"id": self.id, "model": self.model, "description": self.description,
                "channels": self.channels, "loaded": self.brdf is not None}


def parse_entries(data, source: str) -> list[dict]:
    """Check the ``{"id", "spec", "description"}`` entries of a catalog document."""
    if isinstance(data, dict):
        data = data.get("materials")
    if not isinstance(data, list):
        raise CatalogFileError(f"{source}: expected a list of materials (or {{\"materials\": [...]}})")
    out, ids = [], set()
    for i, item in enumerate(data):
        where = f"{source}: materials[{i}]"
        if not isinstance(item, dict):
            raise CatalogFileError(f"{where}: expected an object with id, spec, description")
        unknown = set(item) - {"id", "spec", "description"}
        if unknown:
            raise CatalogFileError(f"{where}: unknown keys {sorted(unknown)}")
        try:
            check_id(item.get("id"))
        except ValueError as e:
            raise CatalogFileError(f"{where}.{e}") from None
        spec = item.get("spec")
        if not isinstance(spec, dict) or not isinstance(spec.get("model"), str):
            raise CatalogFileError(f"{where}.spec: expected an object with a \"model\" name")
        description = item.get("description", "")
        if not isinstance(description, str):
            raise CatalogFileError(f"{where}.description: expected a string")
        if item["id"] in ids:
            raise CatalogFileError(f"{where}: duplicate id {item['id']!r}")
        ids.add(item["id"])
        out.append({"id": item["id"], "spec": spec, "description": description})
    return out


def read_document(path) -> object:
    """Read a JSON or TOML (by the ``.toml`` suffix) file; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise CatalogFileError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        return tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as e:
        raise CatalogFileError(f"{path}: not valid {'TOML' if path.suffix.lower() == '.toml' else 'JSON'}: {e}") from None


def builtin_entries() -> list[dict]:
    """The built-in catalog shipped as package data."""
    text = resources.files("brdf.service").joinpath("data/catalog.json").read_text(encoding="utf-8")
    return parse_entries(json.loads(text), "built-in catalog")


#: origins of materials created over the API (shared through the store, deletable)
WRITTEN = ("api", "upload")


class Catalog:
    """Thread-safe material store with lazy building and an LRU memory budget.

    With a ``store`` folder, materials created over the API are also written there (one
    small JSON record each, under a name hashed from the id), so that every worker and
    replica using the same folder sees the same created and deleted materials. Catalog
    materials (built-in or from the catalog file) are configuration: they cannot be
    deleted over the API.
    """

    def __init__(self, entries=(), budget_bytes: float = 2048 * 2**20, store: Path | None = None):
        self.budget_bytes = float(budget_bytes)
        self.store = None if store is None else Path(store)
        self._entries: dict[str, Entry] = {}
        self._loaded: OrderedDict[str, None] = OrderedDict()
        self._lock = threading.RLock()
        self.evictions = 0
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
        entry = self._entries.get(material_id)
        if self.store is not None:
            if entry is not None and entry.origin in WRITTEN and not self._record(material_id).exists():
                self._forget(entry)  # deleted by another worker
                entry = None
            if entry is None:
                entry = self._adopt(self._record(material_id))
        if entry is None:
            raise MaterialNotFound(material_id)
        return entry

    def list(self) -> list[dict]:
        if self.store is not None and self.store.is_dir():
            for path in self.store.glob("*.json"):
                self._adopt(path)
            for entry in [e for e in self._entries.values() if e.origin in WRITTEN]:
                self.entry(entry.id)
        with self._lock:
            return [e.summary() for e in self._entries.values()]

    # -- the shared store of created materials ---------------------------------------------
    def _record(self, material_id: str) -> Path:
        return self.store / (hashlib.sha256(material_id.encode()).hexdigest()[:40] + ".json")

    def _adopt(self, path: Path) -> Entry | None:
        """The entry of a record written by any worker (``None`` if there is none)."""
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        with self._lock:
            entry = self._entries.get(rec.get("id"))
            if entry is None and isinstance(rec.get("spec"), dict):
                entry = Entry(rec["id"], rec["spec"], rec.get("description", ""), rec.get("origin", "api"),
                              tuple(Path(f) for f in rec.get("files", ())))
                self._entries[entry.id] = entry
            return entry

    def _forget(self, entry: Entry) -> None:
        with self._lock:
            self._unload(entry)
            self._entries.pop(entry.id, None)

    def _write_record(self, entry: Entry) -> None:
        """Create the record; ``MaterialExists`` if another worker created the id first."""
        self.store.mkdir(parents=True, exist_ok=True)
        rec = {"id": entry.id, "spec": entry.spec, "description": entry.description, "origin": entry.origin,
               "files": [str(f) for f in entry.files]}
        try:
            fd = os.open(self._record(entry.id), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise MaterialExists(f"material {entry.id!r} exists already") from None
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(rec, f)

    def loaded_count(self) -> int:
        return len(self._loaded)

    def cache_bytes(self) -> int:
        with self._lock:
            return sum(_entry_nbytes(self._entries[i]) for i in self._loaded if i in self._entries)

    # -- building -------------------------------------------------------------------
    def brdf(self, material_id: str):
        """The built BRDF of a material, building it on first use (blocking)."""
        entry = self.entry(material_id)
        brdf = entry.brdf
        if brdf is None:
            with entry.lock:
                if entry.brdf is None:
                    self._build(entry)
                brdf = entry.brdf
        self._touch(material_id)
        return brdf

    def loaded(self, material_id: str):
        """The BRDF of a material if it is built already (counting the use), else None;
        never builds, so it never blocks for long."""
        brdf = self.entry(material_id).brdf
        if brdf is not None:
            self._touch(material_id)
        return brdf

    def _touch(self, material_id: str) -> None:
        """Count a use: the material becomes the most recently used (LRU)."""
        with self._lock:
            if material_id in self._loaded:
                self._loaded.move_to_end(material_id)

    def _build(self, entry: Entry, register: bool = True) -> None:
        spec = entry.active_spec or entry.spec
        t0 = time.perf_counter()
        try:
            brdf = models.from_spec(spec)
        except ValueError as e:
            raise ValueError(f"material {entry.id!r}: {e}") from None
        entry.load_s = time.perf_counter() - t0
        entry.nbytes = estimate_nbytes(brdf)
        entry.stats = None
        entry.brdf = brdf
        if register:
            self._hold(entry)

    def _hold(self, entry: Entry) -> None:
        """Count a built entry as most recently used and keep the memory budget."""
        with self._lock:
            self._loaded[entry.id] = None
            self._loaded.move_to_end(entry.id)
            self._evict(keep=entry.id)

    def _evict(self, keep: str) -> None:
        total = sum(_entry_nbytes(self._entries[i]) for i in self._loaded)
        for victim in list(self._loaded):
            if total <= self.budget_bytes:
                break
            if victim == keep:
                continue
            e = self._entries[victim]
            total -= _entry_nbytes(e)
            self._unload(e)
            self.evictions += 1

    def _unload(self, entry: Entry) -> None:
        self._loaded.pop(entry.id, None)
        entry.brdf, entry.nbytes, entry.stats, entry.tables = None, 0, None, {}

    def set_wavelengths(self, material_id: str, wavelengths) -> bool:
        """Answer with one channel per wavelength (``None``: the spec's own); True if changed."""
        entry = self.entry(material_id)
        target = with_wavelengths(entry.spec, wavelengths) if wavelengths is not None else None
        with entry.lock:
            if (entry.active_spec or None) == target:
                return False
            old = entry.active_spec
            entry.active_spec = target
            with self._lock:
                self._unload(entry)
            try:
                self._build(entry)
            except ValueError:
                entry.active_spec = old
                raise
        return True

    def prepare_scene(self, ids, needs, wavelengths=None) -> dict:
        """Build the named materials (with ``wavelengths`` channels, if given) and what
        ``needs`` uses of them; other materials are left alone. Reports time and memory."""
        ids = list(dict.fromkeys(ids))
        for material_id in ids:
            self.entry(material_id)  # every id known before any work starts
        t0 = time.perf_counter()
        reports = []
        for material_id in ids:
            t1 = time.perf_counter()
            self.set_wavelengths(material_id, wavelengths)
            brdf = self.brdf(material_id)
            load_s = time.perf_counter() - t1
            prepare_s = compute.prepare(brdf, needs)
            entry = self.entry(material_id)
            entry.nbytes = estimate_nbytes(brdf)
            with self._lock:
                self._evict(keep=material_id)
            reports.append({"id": material_id, "channels": int(brdf.channels), "needs": list(needs),
                            "load_seconds": load_s, "prepare_seconds": prepare_s,
                            "memory_bytes": _entry_nbytes(entry)})
        with self._lock:
            loaded = list(self._loaded)
        return {"materials": reports, "seconds": time.perf_counter() - t0,
                "memory_bytes": self.cache_bytes(), "loaded": loaded}

    # -- writes ---------------------------------------------------------------------
    def add(self, material_id: str, spec: dict, description: str = "", origin: str = "api",
            files=()) -> Entry:
        """Add a material after checking that its spec builds (raises ``ValueError``)."""
        check_id(material_id)
        models.registry.parse_spec(spec)
        if origin == "api":
            check_request_spec(spec)
        if material_id in self:
            raise MaterialExists(f"material {material_id!r} exists already")
        entry = Entry(material_id, spec, description, origin, tuple(files))
        with entry.lock:
            self._build(entry, register=False)
        with self._lock:
            if material_id in self._entries:
                raise MaterialExists(f"material {material_id!r} exists already")
            if self.store is not None:
                self._write_record(entry)
            self._entries[material_id] = entry
            self._hold(entry)
        return entry

    def remove(self, material_id: str) -> None:
        """Delete a material created over the API (catalog materials are refused: 409)."""
        entry = self.entry(material_id)
        if entry.origin not in WRITTEN:
            raise MaterialReadOnly(f"material {material_id!r} comes from the catalog and cannot be deleted; "
                                 "change the catalog file instead")
        if self.store is not None:
            self._record(material_id).unlink(missing_ok=True)
        self._forget(entry)
        for path in entry.files:
            Path(path).unlink(missing_ok=True)

    # -- statistics -----------------------------------------------------------------
    def details(self, material_id: str) -> dict:
        """Summary, spec and statistics (builds the material; albedo is estimated once)."""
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
        return {**entry.summary(), "spec": entry.spec, "active_spec": entry.active_spec,
                "origin": entry.origin,
                "statistics": {**entry.stats, "memory_bytes": _entry_nbytes(entry),
                               "load_seconds": entry.load_s}}


def _entry_nbytes(entry: Entry) -> int:
    """Memory a loaded material holds: its arrays plus any exported table files cached."""
    return entry.nbytes + sum(len(b) for b in entry.tables.values())


def table_shape(brdf) -> list[int] | None:
    """The (theta_h, theta_d, phi_d) resolution of a tabulated BRDF, else ``None``."""
    for obj in (brdf, getattr(brdf, "table", None)):
        shape = getattr(obj, "shape", None)
        if isinstance(shape, tuple) and len(shape) >= 3 and all(isinstance(s, int) for s in shape[:3]):
            return list(shape[:3])
    return None

"""Catalog entries: one material's record, the catalog files they come from, and the checks
on ids and specs.

Catalog file layout (JSON)::

    {"materials": [{"id": "copper", "spec": {"model": ...}, "description": "..."}, ...]}

or a bare list of such entries; TOML uses ``[[materials]]`` tables with the same keys.
"""

from __future__ import annotations

import json
import math
import re
import threading
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from .. import compute

#: a material id: 1 to :data:`ID_MAX_LENGTH` of ``A-Z a-z 0-9 . _ -``, not only dots (``.``
#: and ``..`` read as folders in a URL path); a pattern without look-arounds, so that
#: pydantic's regex engine and JSON Schema read it as Python's ``re.fullmatch`` does
ID_PATTERN = r"^[A-Za-z0-9._-]*[A-Za-z0-9_-][A-Za-z0-9._-]*$"
ID_MAX_LENGTH = 64
#: characters of a material's description, however it is created (JSON or multipart)
DESCRIPTION_MAX_LENGTH = 2000
_ID_RE = re.compile(ID_PATTERN)
#: origins of materials created over the API (shared through the store, deletable)
WRITTEN = ("api", "upload")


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
    """``material_id`` if the whole string is a valid id (a trailing newline is not), else
    ``ValueError`` naming the rule."""
    if (not isinstance(material_id, str) or not 1 <= len(material_id) <= ID_MAX_LENGTH
            or not _ID_RE.fullmatch(material_id)):
        shown = material_id[:ID_MAX_LENGTH + 1] if isinstance(material_id, str) else material_id
        raise ValueError(f"id: {shown!r} is not 1 to {ID_MAX_LENGTH} of A-Z a-z 0-9 . _ - (not only dots)")
    return material_id


def check_description(description) -> str:
    """``description`` if it is a string of at most :data:`DESCRIPTION_MAX_LENGTH`
    characters, else ``ValueError``."""
    if not isinstance(description, str):
        raise ValueError("description: expected text")
    if len(description) > DESCRIPTION_MAX_LENGTH:
        raise ValueError(f"description: {len(description)} characters, more than {DESCRIPTION_MAX_LENGTH}")
    return description


#: deepest nesting of objects and lists in a spec sent over HTTP
MAX_SPEC_DEPTH = 32
#: most values (cells x channels, over every table it bakes) a spec sent over HTTP may ask
#: for: those of the largest table :data:`brdf.service.compute.MAX_TABLE_CELLS` in RGB
MAX_TABLE_VALUES = compute.MAX_TABLE_CELLS * 3
#: the grid a table spec bakes when it gives no shape (``brdf.tabulate.specs``)
_DEFAULT_SHAPE = (90, 90, 180)


def check_request_spec(spec, where: str = "spec") -> None:
    """Refuse what a spec sent over HTTP may not do (``ValueError`` naming the key): name
    server files, or ask for tables larger than the service bakes (:func:`check_table_sizes`)."""
    check_table_sizes(spec, where, paths=False)


def check_table_sizes(spec, where: str = "spec", paths: bool = True) -> int:
    """Check the tables a spec would bake before anything is built; return their values.

    Each ``shape`` must be three integers (``[90.0, 90, 180]`` is refused, as the table
    model refuses it, so that no cap is checked on one reading and built on another), of
    at most :data:`brdf.service.compute.MAX_TABLE_CELLS` cells; all the tables of the spec
    together (a table without a shape counts its default 90 x 90 x 180) hold at most
    :data:`MAX_TABLE_VALUES` values, cells times the channels of their source (one per
    wavelength). A nested spec given as JSON text (a ``source`` may be) is read and checked
    like an object; nesting deeper than :data:`MAX_SPEC_DEPTH` is refused. ``paths=False``
    also refuses any ``path`` (a file of the server).
    """
    total = _table_values(spec, where, paths, 0)
    if total > MAX_TABLE_VALUES:
        raise ValueError(f"{where}: its tables hold {total} values (cells x channels) in all, more than "
                         f"{MAX_TABLE_VALUES}")
    return total


def _table_values(spec, where: str, paths: bool, depth: int) -> int:
    if depth > MAX_SPEC_DEPTH:
        raise ValueError(f"{where}: nested more than {MAX_SPEC_DEPTH} levels deep")
    if isinstance(spec, list):
        return sum(_table_values(v, f"{where}[{i}]", paths, depth + 1) for i, v in enumerate(spec))
    if not isinstance(spec, dict):
        return 0
    total = 0
    for key, value in spec.items():
        if key == "path" and not paths:
            raise ValueError(f"{where}.path: file paths are not accepted in a request; upload the file instead")
        if key == "source" and isinstance(value, str):
            try:
                value = json.loads(value)  # as the table model reads a spec given as text
            except ValueError:
                continue  # not a spec: the model refuses it
        total += _table_values(value, f"{where}.{key}", paths, depth + 1)
    if "shape" in spec or (spec.get("model") == "table" and "source" in spec):
        shape = _table_shape(spec.get("shape", list(_DEFAULT_SHAPE)), f"{where}.shape")
        source = spec.get("source")
        if isinstance(source, str):
            try:
                source = json.loads(source)
            except ValueError:
                source = None
        total += math.prod(shape) * spec_channels(source if isinstance(source, dict) else {})
    return total


def _table_shape(shape, where: str) -> list[int]:
    if (not isinstance(shape, list) or len(shape) != 3
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in shape)):
        raise ValueError(f"{where}: expected three integers [n_theta_h, n_theta_d, n_phi_d], got {shape!r}")
    if min(shape) < 1:
        raise ValueError(f"{where}: {shape} must be positive")
    if math.prod(shape) > compute.MAX_TABLE_CELLS:
        raise ValueError(f"{where}: {shape} has more than {compute.MAX_TABLE_CELLS} cells")
    return shape


def spec_channels(spec: dict) -> int:
    """Output channels a spec will have, read from the spec alone (nothing is built)."""
    while isinstance(spec, dict):
        if "wavelengths" in spec and isinstance(spec["wavelengths"], list):
            return len(spec["wavelengths"])
        spec = spec.get("source")
    return 3


@dataclass
class Entry:
    """One material: its spec and, once built, the BRDF and what it costs."""

    id: str
    spec: dict
    description: str = ""
    origin: str = "builtin"
    #: files owned by this material (uploads), deleted with it
    files: tuple[Path, ...] = ()
    #: of an uploaded material, what answers show instead of its file's path:
    #: ``{"name", "format", "bytes", "channels"}`` (:mod:`brdf.service.uploads`)
    upload: dict | None = None
    #: of a material created over the API: new at each creation, stored in its record, so
    #: that a worker holding an older material of the same id knows it is gone ("" otherwise)
    generation: str = ""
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

    @property
    def held_bytes(self) -> int:
        """Memory a loaded material holds: its arrays plus any exported table files cached."""
        return self.nbytes + sum(len(b) for b in self.tables.values())

    def summary(self) -> dict:
        return {"id": self.id, "model": self.model, "description": self.description,
                "channels": self.channels, "loaded": self.brdf is not None}

    def unload(self) -> None:
        """Drop what was built (rebuilt on the next use)."""
        self.brdf, self.nbytes, self.stats, self.tables = None, 0, None, {}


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

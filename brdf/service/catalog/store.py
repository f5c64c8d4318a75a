"""The store shared by the workers: materials created over the API, one small JSON record
each in a folder (``BRDF_DATA_DIR/materials``).

Every worker and replica using the same folder sees the same created and deleted
materials: a record is created exclusively (``O_EXCL``: of two workers creating one id, one
gets :class:`MaterialExists`), named by a hash of the id (nothing from a request becomes a
path), and a worker that holds a material whose record is gone forgets it.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from .entries import Entry, MaterialExists


class SharedStore:
    """Records of created materials in ``folder``."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def _path(self, material_id: str) -> Path:
        return self.folder / (hashlib.sha256(material_id.encode()).hexdigest()[:40] + ".json")

    def exists(self, material_id: str) -> bool:
        return self._path(material_id).exists()

    def read(self, material_id: str) -> Entry | None:
        """The entry of the record of ``material_id``, if any worker has written one."""
        return _entry(self._path(material_id))

    def entries(self) -> list[Entry]:
        """The entries of every record in the store."""
        if not self.folder.is_dir():
            return []
        return [e for e in map(_entry, self.folder.glob("*.json")) if e is not None]

    def create(self, entry: Entry) -> None:
        """Write the record; ``MaterialExists`` if another worker created the id first."""
        self.folder.mkdir(parents=True, exist_ok=True)
        rec = {"id": entry.id, "spec": entry.spec, "description": entry.description, "origin": entry.origin,
               "files": [str(f) for f in entry.files]}
        try:
            fd = os.open(self._path(entry.id), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            raise MaterialExists(f"material {entry.id!r} exists already") from None
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(rec, f)

    def delete(self, material_id: str) -> None:
        self._path(material_id).unlink(missing_ok=True)


def _entry(path: Path) -> Entry | None:
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("id"), str) or not isinstance(rec.get("spec"), dict):
        return None
    return Entry(rec["id"], rec["spec"], rec.get("description", ""), rec.get("origin", "api"),
                 tuple(Path(f) for f in rec.get("files", ())))

"""The store shared by the workers: materials created over the API, one small JSON record
each in a folder (``BRDF_DATA_DIR/materials``), their uploaded files beside it
(``BRDF_DATA_DIR/files``).

What every worker and replica using the same folder can rely on:

* **One record per id, complete or absent.** A record is written to a temporary file,
  flushed to disk (``fsync``, with the files it names), then hard-linked to its final name:
  ``link`` fails if that name exists (of two workers creating one id, one gets
  :class:`MaterialExists`) and never shows a half-written record to a reader. Records are
  named by a hash of the id (nothing from a request becomes a path).
* **Generations.** Each record carries a generation id, new at every creation; a worker
  compares it with the material it holds on every lookup, so a material deleted and
  re-created under the same id by another worker is seen as the new one.
* **Writes in turn.** Creates and deletes hold an exclusive lock on ``.write.lock``
  (``flock``; released by the kernel if the worker dies), so a delete removes exactly the
  generation it was asked to remove.
* **Recovery at start.** Every serving process holds a shared lock on ``.lock`` while it
  lives (:meth:`SharedStore.attach`). The first one of a server start, finding no other
  holder, takes it exclusively for a moment and sweeps what a killed worker may have left:
  temporary records, and upload files that no record names (an upload killed before its
  record was written, a delete killed before its files were removed). A worker that
  restarts beside living ones does not sweep, so it never removes a file a sibling is
  writing. Records whose files are missing are ignored (logged at start), never adopted.

Locks are ``flock`` locks: they order the processes of one host (a folder shared between
hosts gets exclusive creation from ``link`` on any POSIX filesystem, but its sweep and
write ordering only where the filesystem carries ``flock`` between them).
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import logging
import os
import uuid
from pathlib import Path

from .entries import Entry, MaterialExists, MaterialNotFound

log = logging.getLogger("brdf.service")
#: permissions of the store's folders and records: the service's user only
FOLDER_MODE, FILE_MODE = 0o700, 0o600
_TMP_SUFFIX = ".tmp"


def private_folder(path: Path) -> Path:
    """Create ``path`` (and missing parents) readable by this user only; narrow it if it
    exists with wider permissions."""
    path = Path(path)
    path.mkdir(mode=FOLDER_MODE, parents=True, exist_ok=True)
    if path.stat().st_mode & 0o077:
        path.chmod(FOLDER_MODE)
    return path


class SharedStore:
    """Records of created materials in ``folder``."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._attached: int | None = None  # fd holding the shared lock on .lock

    def _path(self, material_id: str) -> Path:
        return self.folder / _record_name(material_id)

    def exists(self, material_id: str) -> bool:
        return self.generation(material_id) is not None

    def generation(self, material_id: str) -> str | None:
        """The generation of the record of ``material_id`` (``None`` if there is none, or
        its files are missing): what a lookup compares with the material it holds, on every
        query, so it reads the record without building an entry."""
        rec = _record(os.path.join(self.folder, _record_name(material_id)))
        if rec is None or rec["id"] != material_id or not all(map(os.path.isfile, rec["files"])):
            return None
        return str(rec.get("generation", ""))

    def read(self, material_id: str) -> Entry | None:
        """The entry of the record of ``material_id``, if any worker has written one (and
        the files it names are there)."""
        entry = _entry(self._path(material_id))
        if entry is None or entry.id != material_id or not _files_present(entry):
            return None
        return entry

    def entries(self) -> list[Entry]:
        """The entries of every record in the store whose files are present."""
        if not self.folder.is_dir():
            return []
        found = (_entry(p) for p in self.folder.glob("*.json"))
        return [e for e in found if e is not None and _files_present(e)]

    # -- writes ---------------------------------------------------------------------
    def create(self, entry: Entry) -> None:
        """Write the record of ``entry`` (its ``generation`` set if empty);
        ``MaterialExists`` if a record of the id exists (a record whose files are missing
        does not count: it is replaced)."""
        if not entry.generation:
            entry.generation = uuid.uuid4().hex
        rec = {"id": entry.id, "generation": entry.generation, "spec": entry.spec,
               "description": entry.description, "origin": entry.origin, "files": [str(f) for f in entry.files],
               "upload": entry.upload}
        for f in entry.files:  # the files first: a record on disk names only files on disk
            _fsync_file(Path(f))
        if entry.files:
            fsync_folder(Path(entry.files[0]).parent)
        final = self._path(entry.id)
        with self._write_lock():
            tmp = self.folder / f".{uuid.uuid4().hex}{_TMP_SUFFIX}"
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE)
            try:
                with os.fdopen(fd, "w", encoding="utf-8") as f:
                    json.dump(rec, f)
                    f.flush()
                    os.fsync(f.fileno())
                old = _entry(final)
                if old is not None and not _files_present(old):
                    log.warning("material %r: replacing its record, whose files are missing", entry.id)
                    final.unlink(missing_ok=True)
                try:
                    os.link(tmp, final)
                except FileExistsError:
                    raise MaterialExists(f"material {entry.id!r} exists already") from None
            finally:
                tmp.unlink(missing_ok=True)
            fsync_folder(self.folder)

    def delete(self, material_id: str, generation: str | None = None) -> Entry:
        """Remove the record of ``material_id`` (only if it is of ``generation``, when
        given), then its files; return its entry. ``MaterialNotFound`` if there is none
        (of that generation): another worker deleted it first."""
        path = self._path(material_id)
        with self._write_lock():
            found = _entry(path)
            if found is None or found.id != material_id or (generation is not None and found.generation != generation):
                raise MaterialNotFound(material_id)
            path.unlink()
            fsync_folder(self.folder)
        for f in found.files:
            Path(f).unlink(missing_ok=True)
        return found

    @contextlib.contextmanager
    def _write_lock(self):
        private_folder(self.folder)
        fd = os.open(self.folder / ".write.lock", os.O_RDWR | os.O_CREAT, FILE_MODE)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # releases the lock

    # -- life of a serving process --------------------------------------------------
    def attach(self, uploads: Path | None = None) -> bool:
        """Mark this process as serving from the store until :meth:`detach`; if no other
        process is, first :meth:`sweep` what a killed worker left in the store and in the
        ``uploads`` folder (see the module docstring). True if this call swept."""
        if self._attached is not None:
            return False
        private_folder(self.folder)
        fd = os.open(self.folder / ".lock", os.O_RDWR | os.O_CREAT, FILE_MODE)
        swept = False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pass  # others are serving: what looks orphaned may be their write in progress
        else:
            with self._write_lock():
                self.sweep(uploads)
            swept = True
        # no exclusive holder (a sibling sweeping) gets past this until its sweep is done
        fcntl.flock(fd, fcntl.LOCK_SH)
        self._attached = fd
        return swept

    def detach(self) -> None:
        if self._attached is not None:
            os.close(self._attached)
            self._attached = None

    def sweep(self, uploads: Path | None = None) -> dict:
        """Remove temporary records and the files in ``uploads`` that no record names (lock
        files aside); log
        records whose files are missing. Only safe while no other process writes
        (:meth:`attach` calls it so). Returns what it found, by kind."""
        report = {"temporary": 0, "orphans": 0, "missing": []}
        for tmp in self.folder.glob(f".*{_TMP_SUFFIX}"):
            tmp.unlink(missing_ok=True)
            report["temporary"] += 1
        named = set()
        for path in self.folder.glob("*.json"):
            entry = _entry(path)
            if entry is None:
                log.warning("store: %s is not a material record; ignored", path.name)
                continue
            named.update(Path(f).resolve() for f in entry.files)
            if not _files_present(entry):
                log.warning("store: material %r names files that are missing; ignored", entry.id)
                report["missing"].append(entry.id)
        if uploads is not None and Path(uploads).is_dir():
            for path in Path(uploads).iterdir():
                if path.is_file() and not path.name.endswith(".lock") and path.resolve() not in named:
                    path.unlink(missing_ok=True)
                    report["orphans"] += 1
        if report["temporary"] or report["orphans"]:
            log.info("store: removed %d temporary records and %d upload files no record names",
                     report["temporary"], report["orphans"])
        return report


@functools.lru_cache(maxsize=4096)
def _record_name(material_id: str) -> str:
    return hashlib.sha256(material_id.encode()).hexdigest()[:40] + ".json"


def _record(path) -> dict | None:
    """The checked JSON of a record (``id``, ``spec``, ``files`` of the right types), else ``None``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        chunks = [os.read(fd, 1 << 16)]
        while len(chunks[-1]) == 1 << 16:  # a large spec: read on (a record fits one read mostly)
            chunks.append(os.read(fd, 1 << 16))
        rec = json.loads(b"".join(chunks))
    except (OSError, ValueError):
        return None
    finally:
        os.close(fd)
    if not isinstance(rec, dict) or not isinstance(rec.get("id"), str) or not isinstance(rec.get("spec"), dict):
        return None
    files = rec.setdefault("files", [])
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return rec


def _entry(path: Path) -> Entry | None:
    rec = _record(path)
    if rec is None:
        return None
    files = rec["files"]
    return Entry(rec["id"], rec["spec"], str(rec.get("description", "")), str(rec.get("origin", "api")),
                 tuple(Path(f) for f in files), generation=str(rec.get("generation", "")),
                 upload=rec["upload"] if isinstance(rec.get("upload"), dict) else None)


def _files_present(entry: Entry) -> bool:
    return all(Path(f).is_file() for f in entry.files)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_folder(path: Path) -> None:
    """Make a folder's new or removed names durable (what ``rename``/``link`` changed)."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)

"""Material files sent to ``POST /v1/materials`` (multipart): recognised, checked, stored.

The format is recognised from the content (OpenEXR magic number; the RGL ``.bsdf`` tensor
file's identifier; MERL header whose dimensions match the file length) or, for ONNX fits, which have no magic number, from the
``.onnx`` suffix of the uploaded name. The file is stored in the data folder's ``files``
under a name the server makes up (nothing from the request becomes a path).

Every upload is checked before it becomes a material (:func:`store_checked`): written to a
private temporary file (mode 0600; the folder is 0700), checked there by
:func:`brdf.tabulate.checks.check_material_file` (an EXR's header against the limits of
:mod:`brdf.tabulate.limits` before any pixel is decoded, a MERL header against the file's
length, an ONNX graph validated and run once in a child process with time and memory
limits), and only then renamed into place. A refused upload leaves nothing behind, and
no record ever names a file that was not checked. At most :data:`MAX_CHECKS` checks run at
once in one worker (each may take the child's memory limit); an upload that finds them
busy for :data:`CHECK_WAIT_S` is refused with :class:`Busy` (503, Retry-After).

Errors name the upload by :func:`display_name` of its filename, never by a server path.
What answers show of an upload is :func:`display_name`, the format, the size in bytes and
the channels (the ``upload`` record of the material), never where it is stored.

Data quota
----------
The files of the uploads folder (those being checked included) total at most
``BRDF_DATA_MAX_MB``. An upload that would pass it is refused with :class:`QuotaExceeded`,
answered **507 Insufficient Storage** with a JSON ``detail`` giving the quota and what is in
use: the request itself is well formed, but the server has no room for it until uploaded
materials are deleted (a 413 would tell the client its request is too large, which a small
file past a full quota is not). A disk that fills up while a file is written is answered the
same way. The workers sharing a data folder count under an exclusive ``flock`` of
``files/.quota.lock``, held while the folder is measured and the temporary file written,
and again while it is renamed, so two concurrent uploads never both fit into the same
room. A temporary file is counted while its writer holds a lock on it; one whose writer is
gone (a killed worker; the kernel dropped its lock) is removed by the next upload.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import struct
import tempfile
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path

from .catalog.store import fsync_folder

EXR_MAGIC = b"\x76\x2f\x31\x01"
#: the first bytes of an RGL ``.bsdf`` file (a tensor file, :mod:`brdf.tabulate.rgl.tensor`)
RGL_MAGIC = b"tensor_file\0"
MERL_HEADER = struct.Struct("<3i")
#: permissions of an uploaded file (the service's user only)
FILE_MODE = 0o600
#: longest upload name an answer shows (characters)
MAX_NAME = 128
#: checks of uploaded files running at once in one worker, and how long an upload waits for one
MAX_CHECKS = 2
CHECK_WAIT_S = 120.0

_SUFFIX = {"exr": ".exr", "merl": ".binary", "onnx": ".onnx", "rgl": ".bsdf"}
_PART = ".part"
_QUOTA_LOCK = ".quota.lock"
_checks = threading.BoundedSemaphore(MAX_CHECKS)


class QuotaExceeded(Exception):
    """No room for an upload within ``BRDF_DATA_MAX_MB`` (answered 507)."""


class Busy(Exception):
    """Every check slot of this worker stayed taken (answered 503 with Retry-After)."""


@dataclass(frozen=True)
class Stored:
    """A checked upload in its place: its path, the spec of its material and what answers
    show of it (``{"name", "format", "bytes", "channels"}``)."""

    path: Path
    spec: dict
    upload: dict


def display_name(filename: str | None) -> str:
    """The upload's name as errors and answers show it: the last component of the client's
    filename (after ``/`` or ``\\``), printable characters only, at most :data:`MAX_NAME`;
    ``"upload"`` when nothing (or only dots) is left."""
    name = re.split(r"[\\/]", filename or "")[-1]
    name = "".join(c for c in name if c.isprintable()).strip()[:MAX_NAME]
    return name if name.strip(".") else "upload"


def detect_format(data: bytes, filename: str | None) -> str:
    """``"exr"``, ``"merl"``, ``"rgl"`` or ``"onnx"``; ``ValueError`` naming the upload and what
    was expected."""
    if data[:4] == EXR_MAGIC:
        return "exr"
    if data[:len(RGL_MAGIC)] == RGL_MAGIC:
        return "rgl"
    if len(data) >= MERL_HEADER.size:
        dims = MERL_HEADER.unpack_from(data)
        if all(0 < d <= 4096 for d in dims) and len(data) == MERL_HEADER.size + 3 * 8 * dims[0] * dims[1] * dims[2]:
            return "merl"
    if (filename or "").lower().endswith(".onnx"):
        return "onnx"
    raise ValueError(
        f"{display_name(filename)}: not a recognised material file (expected a MERL .binary whose header "
        f"matches its length, an OpenEXR table, an RGL .bsdf file, or an .onnx fit); got {len(data)} bytes"
    )


def spec_of(path: Path, fmt: str) -> dict:
    """The spec of the material of a stored file."""
    return {"model": {"onnx": "neural", "rgl": "rgl"}.get(fmt, "table"), "path": str(path)}


def store_checked(data: bytes, fmt: str, name: str, folder: Path, quota_bytes: float, check=None) -> Stored:
    """Write ``data`` (format ``fmt``, shown as ``name``) into ``folder`` under a fresh name,
    check it, and return it :class:`Stored`; nothing is left in ``folder`` when it raises.

    ``check(path, fmt, name) -> {"channels": C, ...}`` defaults to
    :func:`brdf.tabulate.checks.check_material_file` (``ValueError`` naming ``name``).
    Raises :class:`QuotaExceeded` when the files of ``folder`` would pass ``quota_bytes``,
    :class:`Busy` when no check slot frees up in :data:`CHECK_WAIT_S`. Blocking (the check of
    an ONNX file waits for its child process): call it in a worker thread.
    """
    if check is None:
        from brdf.tabulate.checks import check_material_file as check
    folder = Path(folder)
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    stem = uuid.uuid4().hex
    tmp, final = folder / f".{stem}{_SUFFIX[fmt]}{_PART}", folder / f"{stem}{_SUFFIX[fmt]}"
    if not _checks.acquire(timeout=CHECK_WAIT_S):
        raise Busy(f"{name}: every check of uploaded files is busy; try again shortly")
    fd, renamed = None, False
    try:
        with _quota_lock(folder):
            used = usage(folder)
            if used + len(data) > quota_bytes:
                raise QuotaExceeded(
                    f"{name}: {len(data)} bytes do not fit in the data quota of {quota_bytes / 2**20:g} MiB "
                    f"(BRDF_DATA_MAX_MB): {used} bytes of uploads are stored; delete uploaded materials to make room")
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE)
            fcntl.flock(fd, fcntl.LOCK_EX)  # "being written": usage() counts it and leaves it alone
            try:
                _write_all(fd, data)
                os.fsync(fd)
            except OSError as e:
                if e.errno in (errno.ENOSPC, errno.EDQUOT):
                    raise QuotaExceeded(f"{name}: the data folder's disk is full") from None
                raise
        info = check(tmp, fmt, name)
        with _quota_lock(folder):
            os.rename(tmp, final)
            renamed = True
        fsync_folder(folder)
    except BaseException:
        if fd is not None:
            (final if renamed else tmp).unlink(missing_ok=True)
        raise
    finally:
        if fd is not None:
            os.close(fd)
        _checks.release()
    upload = {"name": name, "format": fmt, "bytes": len(data), "channels": int(info["channels"])}
    return Stored(final, spec_of(final, fmt), upload)


def usage(folder: Path) -> int:
    """Bytes of the files in ``folder``: stored uploads, and temporary files whose writer is
    alive (holds its lock); a temporary file whose writer is gone is removed. Call it
    holding the quota lock."""
    total = 0
    try:
        items = list(os.scandir(folder))
    except FileNotFoundError:
        return 0
    for item in items:
        if item.name == _QUOTA_LOCK or not item.is_file(follow_symlinks=False):
            continue
        if item.name.endswith(_PART) and _abandoned(Path(item.path)):
            Path(item.path).unlink(missing_ok=True)
            continue
        try:
            total += item.stat(follow_symlinks=False).st_size
        except FileNotFoundError:
            pass  # deleted meanwhile
    return total


def _abandoned(path: Path) -> bool:
    """Whether nobody holds the lock of a temporary upload file (its writer died)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


@contextlib.contextmanager
def _quota_lock(folder: Path):
    fd = os.open(folder / _QUOTA_LOCK, os.O_RDWR | os.O_CREAT, FILE_MODE)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view[:1 << 24]):]


def default_data_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="brdf-data-"))

"""Files written whole or not at all: a temporary file in the target's folder, synced, then
renamed into place, so that a crash or an error leaves the old file (or none), never part."""

from __future__ import annotations

import contextlib
import os
import tempfile


def write_text_atomically(path, text: str, mode: int | None = None) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically. ``mode``: the file's permissions (the
    temporary file, and so the result without it, is readable by its owner only)."""
    write_bytes_atomically(path, text.encode("utf-8"), mode)


def write_bytes_atomically(path, data: bytes, mode: int | None = None) -> None:
    """Write ``data`` to ``path`` atomically; ``mode`` as for :func:`write_text_atomically`."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise

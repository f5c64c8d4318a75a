"""Where numba keeps the package's compiled kernels: a folder named for their sources.

numba's cache (``cache=True``) checks only the source file of the compiled function itself
(numba's notes on caching, "Cache invalidation"). A kernel that inlines a helper or reads a
constant of another module would keep a stale compilation after that module changed. So
the cache folder is named for a hash of every kernel source of the package (every module
that imports numba, where compiled functions and their helpers live): a change to any of
them gives a fresh folder, hence a fresh compilation, and unchanged sources keep theirs.

The folder is given to numba through its documented ``NUMBA_CACHE_DIR`` variable, set
when :mod:`brdf` is imported, before any kernel module loads (and numba's configuration
reloaded if numba was imported first). A ``NUMBA_CACHE_DIR`` the user set is the parent of
the folder; otherwise the parent is the package's ``__pycache__``, or the user's cache
directory where that is not writable. Processes started from this one inherit the folder.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
#: prefix of the folder's name (a parent given as such a folder is taken as its parent)
PREFIX = "brdf-kernels-"


def kernel_sources(root: Path = PACKAGE) -> dict[str, bytes]:
    """{path relative to ``root``: contents} of every module under it that imports numba
    (cache folders not searched)."""
    out = {}
    for folder, subfolders, files in os.walk(root):
        subfolders[:] = [d for d in subfolders if d != "__pycache__" and not d.startswith(".")]
        for name in files:
            if name.endswith(".py"):
                with open(os.path.join(folder, name), "rb") as f:
                    text = f.read()
                if b"numba" in text:
                    out[os.path.relpath(os.path.join(folder, name), root).replace(os.sep, "/")] = text
    return out


def sources_key(root: Path = PACKAGE) -> str:
    """Hash of the kernel sources' paths (relative to ``root``) and contents."""
    digest = hashlib.sha256()
    for path, text in sorted(kernel_sources(root).items()):
        digest.update(path.encode() + b"\0" + text + b"\0")
    return digest.hexdigest()[:20]


def _default_parent() -> Path:
    own = PACKAGE / "__pycache__"
    if os.access(own if own.is_dir() else PACKAGE, os.W_OK):
        return own
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "brdf"


def cache_dir(root: Path = PACKAGE, environ=os.environ) -> Path:
    """The folder for the kernels of the sources under ``root``."""
    parent = environ.get("NUMBA_CACHE_DIR")
    if parent and Path(parent).name.startswith(PREFIX):  # inherited from a parent process
        parent = str(Path(parent).parent)
    return Path(parent or _default_parent()) / (PREFIX + sources_key(root))


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` (before any kernel module is imported)."""
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before us: it read its configuration already
        numba.config.reload_config()

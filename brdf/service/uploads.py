"""Material files sent to ``POST /v1/materials`` (multipart): recognised, stored, specified.

The format is recognised from the content (OpenEXR magic number; MERL header whose
dimensions match the file length) or, for ONNX fits, which have no magic number, from the
``.onnx`` suffix of the uploaded name. The file is stored in the data directory under a
name the server makes up (nothing from the request becomes a path).
"""

from __future__ import annotations

import struct
import tempfile
import uuid
from pathlib import Path

EXR_MAGIC = b"\x76\x2f\x31\x01"
MERL_HEADER = struct.Struct("<3i")


def detect_format(data: bytes, filename: str | None) -> str:
    """``"exr"``, ``"merl"`` or ``"onnx"``; ``ValueError`` naming what was expected."""
    if data[:4] == EXR_MAGIC:
        return "exr"
    if len(data) >= MERL_HEADER.size:
        dims = MERL_HEADER.unpack_from(data)
        if all(0 < d <= 4096 for d in dims) and len(data) == MERL_HEADER.size + 3 * 8 * dims[0] * dims[1] * dims[2]:
            return "merl"
    if (filename or "").lower().endswith(".onnx"):
        return "onnx"
    raise ValueError(
        "file: not a recognised material file (expected a MERL .binary whose header matches its "
        f"length, an OpenEXR table, or an .onnx fit); got {len(data)} bytes"
    )


_SUFFIX = {"exr": ".exr", "merl": ".binary", "onnx": ".onnx"}


def store(data: bytes, fmt: str, data_dir: Path) -> tuple[Path, dict]:
    """Write ``data`` under a fresh name in ``data_dir``; return the path and its spec."""
    data_dir.mkdir(parents=True, exist_ok=True)
    path = data_dir / f"{uuid.uuid4().hex}{_SUFFIX[fmt]}"
    path.write_bytes(data)
    spec = {"model": "neural", "path": str(path)} if fmt == "onnx" else {"model": "table", "path": str(path)}
    return path, spec


def default_data_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="brdf-data-"))

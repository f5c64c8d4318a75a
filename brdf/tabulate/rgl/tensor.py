"""The tensor file container of the RGL material format: read and write, sizes checked first.

The ``.bsdf`` files of the EPFL RGL material database (Dupuy and Jakob 2018, "An Adaptive
Parameterization for Efficient Material Acquisition and Rendering", ACM TOG 37(6)) are
*tensor files*, the container of Mitsuba (``src/core/tensor.cpp`` and
``src/python/python/tensor_io.py`` of Mitsuba 3 read and write it). Layout, all integers
little-endian:

==========  ==========================================================================
bytes       meaning
==========  ==========================================================================
12          the identifier ``b"tensor_file\\0"``
2           version: major 1, minor 0
4           n, the number of fields (uint32)
per field   name length L (uint16), the name (L bytes, UTF-8), ndim (uint16),
            dtype code (uint8, :data:`DTYPES`), offset of the data from the file's
            start (uint64), the shape (ndim uint64)
data        each field's elements, C order (last axis contiguous), at its offset
==========  ==========================================================================

:func:`read` checks every size in the header against the file's length before anything
is allocated: a truncated or hostile file costs at most its own header's worth of memory
before it is refused, and every error names the file and the field.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import numpy as np

from ..files import write_bytes_atomically

MAGIC = b"tensor_file\0"
VERSION = (1, 0)
#: dtype codes of the container (Mitsuba's ``Struct::Type``, as its tensor_io.py maps them)
DTYPES = {1: np.uint8, 2: np.int8, 3: np.uint16, 4: np.int16, 5: np.uint32, 6: np.int32,
          7: np.uint64, 8: np.int64, 9: np.float16, 10: np.float32, 11: np.float64}
CODES = {np.dtype(t): c for c, t in DTYPES.items()}
#: fixed part of the file header: identifier, version, field count
_HEAD = len(MAGIC) + 2 + 4
#: smallest header of one field: name length, ndim, dtype, offset (no name, no axes)
_FIELD_HEAD = 2 + 2 + 1 + 8
#: at most this many axes per field (the format's fields have 1 to 5)
MAX_NDIM = 16


@dataclass(frozen=True)
class Field:
    """One field of a tensor file's header: ``dtype`` (little-endian numpy dtype), ``shape``,
    ``offset`` of its data from the start of the file, in bytes."""

    name: str
    dtype: np.dtype
    shape: tuple
    offset: int

    @property
    def nbytes(self) -> int:
        n = 1
        for s in self.shape:
            n *= s
        return n * self.dtype.itemsize


def _fail(path, what: str) -> ValueError:
    return ValueError(f"{os.fspath(path)}: {what}")


def read_header(path) -> dict[str, Field]:
    """The fields of the tensor file at ``path``, by name, each checked to lie inside the file.

    Raises ``ValueError`` naming the file (and the field) for a file that is too short, has
    another identifier or version, a field header running past the end of the file, an
    unknown dtype, a repeated name, or data beyond the end of the file.
    """
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if size < _HEAD:
            raise _fail(path, f"not a tensor file: {size} bytes, shorter than its {_HEAD}-byte header (truncated?)")
        head = f.read(_HEAD)
        if head[:12] != MAGIC:
            raise _fail(path, "not a tensor file: it does not start with 'tensor_file\\0'")
        version = tuple(head[12:14])
        if version != VERSION:
            raise _fail(path, f"tensor file version {version[0]}.{version[1]}, only 1.0 is known")
        (n_fields,) = struct.unpack("<I", head[14:18])
        if n_fields * _FIELD_HEAD > size - _HEAD:
            raise _fail(path, f"header names {n_fields} fields, more than its {size} bytes can hold (truncated?)")
        fields: dict[str, Field] = {}
        pos = _HEAD

        def take(n: int, what: str) -> bytes:
            nonlocal pos
            if pos + n > size:
                raise _fail(path, f"{what}: the header runs past the end of the file at byte {size} (truncated?)")
            b = f.read(n)
            pos += n
            return b

        for i in range(n_fields):
            (name_length,) = struct.unpack("<H", take(2, f"field {i}"))
            try:
                name = take(name_length, f"field {i}").decode("utf-8")
            except UnicodeDecodeError:
                raise _fail(path, f"field {i}: its name is not UTF-8") from None
            ndim, code, offset = struct.unpack("<HBQ", take(11, f"field '{name}'"))
            if code not in DTYPES:
                raise _fail(path, f"field '{name}': unknown dtype code {code}")
            if ndim > MAX_NDIM:
                raise _fail(path, f"field '{name}': {ndim} axes, at most {MAX_NDIM} are read")
            shape = struct.unpack(f"<{ndim}Q", take(8 * ndim, f"field '{name}'"))
            if name in fields:
                raise _fail(path, f"field '{name}' appears twice")
            field = Field(name, np.dtype(DTYPES[code]).newbyteorder("<"), tuple(int(s) for s in shape), int(offset))
            if field.offset + field.nbytes > size:
                raise _fail(path, f"field '{name}': {field.nbytes} bytes of data at offset {field.offset} run past "
                            f"the end of the file at byte {size} (truncated?)")
            fields[name] = field
    return fields


def read(path, names=None) -> tuple[dict[str, Field], dict[str, np.ndarray]]:
    """(header, arrays) of the tensor file at ``path``: the arrays of the fields ``names``
    (every field without it), each read only after the whole header was checked by
    :func:`read_header`. A name not in the file raises ``ValueError`` naming it."""
    fields = read_header(path)
    names = list(fields) if names is None else list(names)
    for name in names:
        if name not in fields:
            raise _fail(path, f"field '{name}' is missing")
    out = {}
    with open(path, "rb") as f:
        for name in names:
            field = fields[name]
            f.seek(field.offset)
            data = f.read(field.nbytes)
            if len(data) != field.nbytes:  # the file shrank since read_header
                raise _fail(path, f"field '{name}': the file ends inside its data (truncated?)")
            out[name] = np.frombuffer(data, dtype=field.dtype).reshape(field.shape)
    return fields, out


def encode(arrays: dict, align: int = 8) -> bytes:
    """The tensor file holding ``arrays`` (name -> array, or str stored as uint8 UTF-8), each
    field's data aligned to ``align`` bytes, in the order given."""
    values = {}
    for name, v in arrays.items():
        if isinstance(v, str):
            v = np.frombuffer(v.encode("utf-8"), dtype=np.uint8)
        v = np.ascontiguousarray(v)
        dt = v.dtype.newbyteorder("=") if v.dtype.byteorder not in "=|" else v.dtype
        if np.dtype(dt) not in CODES:
            raise ValueError(f"field '{name}': dtype {v.dtype} has no code in the tensor file format")
        values[name] = v.astype(v.dtype.newbyteorder("<"), copy=False)
    header = bytearray(MAGIC + bytes(VERSION) + struct.pack("<I", len(values)))
    spans = []
    for name, v in values.items():
        label = name.encode("utf-8")
        header += struct.pack("<H", len(label)) + label
        header += struct.pack("<HB", v.ndim, CODES[np.dtype(v.dtype.newbyteorder("="))])
        spans.append(len(header))
        header += struct.pack("<Q", 0) + struct.pack(f"<{v.ndim}Q", *v.shape)
    out = bytearray(header)
    for at, v in zip(spans, values.values()):
        pos = -(-len(out) // align) * align
        out += bytes(pos - len(out))
        out[at:at + 8] = struct.pack("<Q", pos)
        out += v.tobytes()
    return bytes(out)


def write(path, arrays: dict, align: int = 8) -> None:
    """Write ``arrays`` as a tensor file (:func:`encode`), atomically."""
    write_bytes_atomically(path, encode(arrays, align), mode=0o644)

"""MERL BRDF database ``.binary`` files (Matusik, Pfister, Brand & McMillan 2003).

Layout: three little-endian int32 (n_theta_h, n_theta_d, n_phi_d) = (90, 90, 180), then
all red, all green, all blue values as little-endian float64, each block indexed
``phi_d + n_phi_d * (theta_d + n_theta_d * theta_h)``. A stored value s becomes
f = s * scale with scales 1/1500, 1.15/1500, 1.66/1500 for R, G, B (computed in that
order, as MERL's reference reader does). A negative value means "not measured".

The reader checks the header and the file size before reading any value (a malicious
header cannot cause an allocation beyond the file's own size) and names the file in
every error. The writer produces files that read back to exactly the same values:
where ``f / scale`` does not multiply back to f it moves the stored value by an ulp,
and a table that was read from a MERL file and is unchanged writes the original bytes.
"""

from __future__ import annotations

import os

import numpy as np

from .table import MERL_SHAPE, HalfAngleTable

#: MERL's RGB scales, f = stored * scale
SCALES = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
HEADER_BYTES = 12


class MerlFormatError(ValueError):
    """A file that is not a valid MERL ``.binary`` (the message names the file)."""


def _dims_from_header(name, header: bytes, size: int):
    if len(header) < HEADER_BYTES:
        raise MerlFormatError(f"{name}: not a MERL .binary file: {size} bytes, shorter than the 12-byte header")
    dims = tuple(int(x) for x in np.frombuffer(header[:HEADER_BYTES], dtype="<i4"))
    if dims != MERL_SHAPE:
        raise MerlFormatError(
            f"{name}: not a MERL .binary file: header dimensions {list(dims)}, expected {list(MERL_SHAPE)}")
    expected = HEADER_BYTES + 3 * 8 * int(np.prod(dims))
    if size != expected:
        raise MerlFormatError(f"{name}: truncated or padded MERL file: {size} bytes, expected {expected}")
    return dims


def read_raw(path, name: str | None = None) -> np.ndarray:
    """The stored float64 values as (3, n_theta_h, n_theta_d, n_phi_d), checked; errors
    name the file ``name`` (default: the path)."""
    path = os.fspath(path)
    name = path if name is None else name
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            header = f.read(HEADER_BYTES)
            dims = _dims_from_header(name, header, size)
            raw = np.fromfile(f, dtype="<f8", count=3 * int(np.prod(dims)))
    except OSError as e:
        raise MerlFormatError(f"{name}: cannot read: {e.strerror or e}") from None
    if raw.size != 3 * int(np.prod(dims)):
        raise MerlFormatError(f"{name}: truncated MERL file")
    raw = raw.reshape((3,) + dims)
    if not np.all(np.isfinite(raw)):
        bad = int(np.count_nonzero(~np.isfinite(raw)))
        raise MerlFormatError(f"{name}: invalid MERL content: {bad} values are NaN or infinite")
    return raw


def read(path, interpolation: str = "linear", name: str | None = None) -> HalfAngleTable:
    """Load a MERL ``.binary`` file as a :class:`HalfAngleTable` (f in 1/sr); errors name
    the file ``name`` (default: the path), as does the table's source."""
    raw = read_raw(path, name)
    values = np.empty(raw.shape[1:] + (3,))
    for c in range(3):
        values[..., c] = raw[c] * SCALES[c]
    table = HalfAngleTable(values, theta_h="sqrt", interpolation=interpolation,
                           source={"file": os.path.basename(os.fspath(path) if name is None else name)}, path=os.fspath(path))
    table._raw_merl = raw
    return table


def stored_values(table: HalfAngleTable) -> np.ndarray:
    """The float64 values to store, (3, nh, nd, np), so that reading gives table.values."""
    if table.shape != MERL_SHAPE or table.channels != 3 or table.theta_h != "sqrt":
        raise ValueError(
            f"MERL .binary holds only {list(MERL_SHAPE)} RGB tables with the sqrt theta_h mapping; "
            f"this table is {list(table.shape)} with {table.channels} channels, theta_h={table.theta_h!r} "
            "(save it as .exr)")
    raw = table._raw_merl
    v = np.moveaxis(table.values, 3, 0)
    if raw is not None and all(np.array_equal(raw[c] * SCALES[c], v[c]) for c in range(3)):
        return raw
    out = np.empty_like(v)
    for c in range(3):
        s = v[c] / SCALES[c]
        # where s * scale does not give the value back exactly, try the neighbouring doubles
        for step in (np.inf, -np.inf):
            wrong = s * SCALES[c] != v[c]
            if not wrong.any():
                break
            t = np.nextafter(s, step)
            s = np.where(wrong & (t * SCALES[c] == v[c]), t, s)
        out[c] = s
    return out


def write(table: HalfAngleTable, path) -> None:
    """Write ``table`` (90x90x180 RGB, sqrt mapping) as a MERL ``.binary`` file."""
    raw = stored_values(table)
    with open(path, "wb") as f:
        f.write(np.array(MERL_SHAPE, dtype="<i4").tobytes())
        np.ascontiguousarray(raw, dtype="<f8").tofile(f)

"""Half-angle tables as OpenEXR images (layout documented in docs/table-format.md).

One scanline part, FLOAT pixels, ZIP compression. The image is n_phi_d wide and
n_theta_h * n_theta_d high: pixel (row = i_theta_h * n_theta_d + i_theta_d,
column = i_phi_d) holds bin (i_theta_h, i_theta_d, i_phi_d). Channels R, G, B, or one
per wavelength named ``<nm>nm`` (e.g. ``550nm``). Header attributes:

=================  ======  ===================================================
name               type    meaning
=================  ======  ===================================================
brdfFormat         string  ``brdf-table/1``
brdfShape          v3i     [n_theta_h, n_theta_d, n_phi_d]
brdfThetaHalf      string  ``sqrt`` or ``linear``
brdfChannels       string  channel names in table order, comma separated
brdfWavelengths    string  JSON list of nm (spectral tables only)
units              string  ``1/sr``
brdfSource         string  JSON: the spec, or {"file": name, "sha256": hex}
brdfError          float   the bake's measured error E (see tabulate.metrics)
brdfErrorInfo      string  JSON: metric, interpolation, pairs, seed
=================  ======  ===================================================

Negative values (not measured) are stored as they are.

Anisotropic (4D) tables (:class:`brdf.tabulate.tables.table4d.AnisotropicTable`) use the
same layout with phi_h as another slab in the rows: the image is n_phi_d wide and
n_theta_h * n_phi_h * n_theta_d high, pixel (row = (i_theta_h * n_phi_h + i_phi_h) *
n_theta_d + i_theta_d, column = i_phi_d) holding bin (i_theta_h, i_phi_h, i_theta_d,
i_phi_d), with ``brdfFormat`` ``brdf-table4d/1`` and, instead of the v3i ``brdfShape``:

=================  ======  ===================================================
brdfShape          string  JSON [n_theta_h, n_phi_h, n_theta_d, n_phi_d]
brdfAxes           string  ``theta_h,phi_h,theta_d,phi_d`` (the index order)
brdfSymmetry       string  ``general`` (phi_h in [0, 2 pi)) or ``orthotropic``
                           (phi_h in [0, pi/2])
brdfIsotropic      int     1 when the source was isotropic, else 0
=================  ======  ===================================================

Before any pixel is decoded, :func:`check_file` reads the header from the file's bytes
itself (the OpenEXR file layout: magic number, version and flags, then attributes
``name\\0 type\\0 size value`` until a null byte, then the chunk offset table), checks
every size against the file's length, and checks the channel count and the decoded size
(width x height x bytes per pixel) against :mod:`brdf.tabulate.limits`: a small file
cannot make the reader allocate more than those limits allow.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass

import numpy as np

from .. import limits
from .table import HalfAngleTable, check_mapping, check_shape

FORMAT = "brdf-table/1"
#: the format of anisotropic tables (phi_h a slab of the image rows)
FORMAT_4D = "brdf-table4d/1"
AXES_4D = "theta_h,phi_h,theta_d,phi_d"


class ExrFormatError(ValueError):
    """A file that is not a valid table EXR (the message names the file)."""


def channel_names(table: HalfAngleTable) -> list[str]:
    if table.wavelengths is None:
        if table.channels == 3:
            return ["R", "G", "B"]
        if table.channels == 1:
            return ["Y"]
        return [f"C{i}" for i in range(table.channels)]
    return [f"{w:g}nm".replace(".", "_") for w in table.wavelengths]


def write(table: HalfAngleTable, path) -> None:
    import OpenEXR

    if len(table.shape) == 4:
        return _write4d(table, path)
    nh, nd, npd = table.shape
    names = channel_names(table)
    header = {**_common_header(table), "brdfFormat": FORMAT, "brdfShape": np.array([nh, nd, npd], dtype=np.int32)}
    channels = {
        name: np.ascontiguousarray(table.values[..., c].reshape(nh * nd, npd), dtype=np.float32)
        for c, name in enumerate(names)
    }
    OpenEXR.File(header, channels).write(os.fspath(path))


def _common_header(table) -> dict:
    """The attributes both layouts share (channels, units, source, error)."""
    import OpenEXR

    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "brdfThetaHalf": table.theta_h,
        "brdfChannels": ",".join(channel_names(table)),
        "units": "1/sr",
        "brdfSource": table.source_json(),
    }
    if table.wavelengths is not None:
        header["brdfWavelengths"] = json.dumps([float(w) for w in table.wavelengths])
    if table.error is not None:
        header["brdfError"] = float(table.error["value"])
        header["brdfErrorInfo"] = json.dumps(table.error, sort_keys=True)
    return header


def _write4d(table, path) -> None:
    """An anisotropic table: phi_h a slab of the rows (see the module notes)."""
    import OpenEXR

    nh, nph, nd, npd = table.shape
    header = {**_common_header(table), "brdfFormat": FORMAT_4D, "brdfShape": json.dumps([nh, nph, nd, npd]),
              "brdfAxes": AXES_4D, "brdfSymmetry": table.symmetry, "brdfIsotropic": int(bool(table.isotropic))}
    channels = {
        name: np.ascontiguousarray(table.values[..., c].reshape(nh * nph * nd, npd), dtype=np.float32)
        for c, name in enumerate(channel_names(table))
    }
    OpenEXR.File(header, channels).write(os.fspath(path))


MAGIC = b"\x76\x2f\x31\x01"
#: version-field flags (OpenEXR file layout)
_TILED, _LONG_NAMES, _DEEP, _MULTIPART = 0x200, 0x400, 0x800, 0x1000
#: bytes of one sample of each pixel type: UINT, HALF, FLOAT
_SAMPLE_BYTES = {0: 4, 1: 2, 2: 4}
_PIXEL_TYPES = {0: "UINT", 1: "HALF", 2: "FLOAT"}
#: scanlines per chunk of each compression (NONE, RLE, ZIPS, ZIP, PIZ, PXR24, B44, B44A, DWAA, DWAB)
_LINES_PER_CHUNK = (1, 1, 1, 16, 32, 16, 32, 32, 32, 256)
#: a header longer than this is refused (a table's is under 2 KiB)
MAX_HEADER_BYTES = 1 << 20


@dataclass(frozen=True)
class ExrLayout:
    """What the header of a single-part scanline EXR declares."""

    width: int
    height: int
    channels: tuple  # ((name, pixel type, x sampling, y sampling), ...)
    compression: int
    header_bytes: int  # magic, version and attributes, up to the offset table
    file_bytes: int

    @property
    def decoded_bytes(self) -> int:
        return self.width * self.height * sum(_SAMPLE_BYTES[c[1]] for c in self.channels)


def _cstring(data: bytes, at: int, limit: int, name: str, what: str) -> tuple[str, int]:
    end = data.find(b"\0", at, at + limit + 1)
    if end < 0:
        raise ExrFormatError(f"{name}: truncated or damaged header: {what} without its terminating null byte")
    return data[at:end].decode("latin-1"), end + 1


def _channel_list(value: bytes, name: str) -> tuple:
    out, at = [], 0
    while True:
        if at >= len(value):
            raise ExrFormatError(f"{name}: damaged header: channel list without its terminating null byte")
        if value[at] == 0:
            return tuple(out)
        ch, at = _cstring(value, at, 255, name, "a channel name")
        if at + 16 > len(value):
            raise ExrFormatError(f"{name}: damaged header: channel {ch!r} is cut short")
        ptype, _linear, xs, ys = struct.unpack_from("<iB3xii", value, at)
        at += 16
        if ptype not in _SAMPLE_BYTES:
            raise ExrFormatError(f"{name}: damaged header: channel {ch!r} has pixel type {ptype}")
        out.append((ch, ptype, xs, ys))


def parse_layout(data: bytes, file_bytes: int, name: str) -> ExrLayout:
    """The layout an EXR header declares, read from ``data`` (the file's first bytes, at
    most :data:`MAX_HEADER_BYTES`) of a file of ``file_bytes`` bytes; ``ExrFormatError``
    naming ``name`` for a truncated, damaged or unsupported header."""
    if len(data) < 8 or data[:4] != MAGIC:
        raise ExrFormatError(f"{name}: not an OpenEXR file (no OpenEXR magic number)")
    (version,) = struct.unpack_from("<I", data, 4)
    if version & 0xFF != 2:
        raise ExrFormatError(f"{name}: OpenEXR file version {version & 0xFF}, expected 2")
    for flag, what in ((_MULTIPART, "multi-part"), (_DEEP, "deep"), (_TILED, "tiled")):
        if version & flag:
            raise ExrFormatError(f"{name}: a {what} OpenEXR file; a table is one scanline part")
    name_limit = 255 if version & _LONG_NAMES else 31
    attrs, at = {}, 8
    while True:
        if at >= len(data):
            raise ExrFormatError(f"{name}: truncated header (no end of the attribute list "
                                 f"within {min(len(data), MAX_HEADER_BYTES)} bytes)")
        if data[at] == 0:
            at += 1
            break
        key, at = _cstring(data, at, name_limit, name, "an attribute name")
        kind, at = _cstring(data, at, name_limit, name, f"the type of attribute {key!r}")
        if at + 4 > len(data):
            raise ExrFormatError(f"{name}: truncated header at attribute {key!r}")
        (size,) = struct.unpack_from("<i", data, at)
        at += 4
        if size < 0 or at + size > len(data):
            raise ExrFormatError(f"{name}: truncated or damaged header: attribute {key!r} declares "
                                 f"{size} bytes, {len(data) - at} left")
        attrs[key] = (kind, data[at:at + size])
        at += size
    for key, kind, size in (("channels", "chlist", None), ("compression", "compression", 1),
                            ("dataWindow", "box2i", 16)):
        if key not in attrs:
            raise ExrFormatError(f"{name}: damaged header: no {key!r} attribute")
        if attrs[key][0] != kind or (size is not None and len(attrs[key][1]) != size):
            raise ExrFormatError(f"{name}: damaged header: attribute {key!r} is not a {kind}")
    channels = _channel_list(attrs["channels"][1], name)
    compression = attrs["compression"][1][0]
    if compression >= len(_LINES_PER_CHUNK):
        raise ExrFormatError(f"{name}: unknown compression {compression}")
    x0, y0, x1, y1 = struct.unpack("<4i", attrs["dataWindow"][1])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if width < 1 or height < 1:
        raise ExrFormatError(f"{name}: damaged header: data window {width} x {height}")
    chunks = -(-height // _LINES_PER_CHUNK[compression])
    # the offset table (8 bytes a chunk) and each chunk's 8-byte head must lie in the file
    if at + 16 * chunks > file_bytes:
        raise ExrFormatError(f"{name}: truncated file: {height} scanlines need {chunks} chunks, "
                             f"more than {file_bytes} bytes can hold")
    return ExrLayout(width, height, channels, compression, at, file_bytes)


def check_layout(layout: ExrLayout, name: str, *, max_channels: int = limits.EXR_MAX_CHANNELS,
                 max_decoded_bytes: int = limits.EXR_MAX_DECODED_BYTES,
                 max_ratio: float = limits.EXR_MAX_RATIO) -> None:
    """``LimitExceeded``/``ExrFormatError`` naming ``name`` unless the layout is a table's
    (FLOAT channels at full resolution) within the limits."""
    n = len(layout.channels)
    if n > max_channels:
        raise limits.LimitExceeded(f"{name}: {n} channels, at most {max_channels} allowed")
    for ch, ptype, xs, ys in layout.channels:
        if ptype != 2:
            raise ExrFormatError(f"{name}: channel {ch} is {_PIXEL_TYPES[ptype]}, expected FLOAT (float32)")
        if (xs, ys) != (1, 1):
            raise ExrFormatError(f"{name}: channel {ch} is subsampled ({xs}, {ys}); a table channel is not")
    decoded = layout.decoded_bytes
    if decoded > max_decoded_bytes:
        raise limits.LimitExceeded(f"{name}: decodes to {decoded / limits.MIB:.1f} MiB, "
                                   f"at most {max_decoded_bytes / limits.MIB:g} MiB allowed")
    if decoded > max_ratio * layout.file_bytes:
        raise limits.LimitExceeded(
            f"{name}: decodes to {decoded / limits.MIB:.1f} MiB from a {layout.file_bytes / 1024:.1f} KiB file "
            f"(ratio {decoded / layout.file_bytes:.0f}, at most {max_ratio:g} allowed)")


def check_file(path, name: str | None = None, **limit_kw) -> ExrLayout:
    """Read the header of the EXR at ``path`` from its bytes (bounded read) and check it
    against the limits (keyword arguments of :func:`check_layout`); ``ValueError`` naming
    ``name`` (default: the path) when it is not within them. Decodes nothing."""
    path = os.fspath(path)
    name = path if name is None else name
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            data = f.read(MAX_HEADER_BYTES)
    except FileNotFoundError:
        raise ExrFormatError(f"{name}: no such file") from None
    except OSError as e:
        raise ExrFormatError(f"{name}: cannot read: {e.strerror or e}") from None
    layout = parse_layout(data, size, name)
    check_layout(layout, name, **limit_kw)
    return layout


def read_header(path, name: str | None = None, **limit_kw) -> dict:
    """The header attributes of a table EXR (checked, :func:`check_file` first), without
    reading pixels."""
    import OpenEXR

    path = os.fspath(path)
    name = path if name is None else name
    check_file(path, name, **limit_kw)
    try:
        header = OpenEXR.File(path, header_only=True).header()
    except Exception as e:  # the binding raises RuntimeError for any damage
        raise ExrFormatError(f"{name}: not a readable OpenEXR file: {_without(e, path, name)}") from None
    return _check_header(name, header)


def _without(error: Exception, path: str, name: str) -> str:
    """The binding's message with the file's path replaced by its name."""
    return str(error).replace(path, name)


def _check_header(name, header: dict) -> dict:
    if header.get("brdfFormat") == FORMAT_4D:
        return _check_header4d(name, header)
    if header.get("brdfFormat") != FORMAT:
        raise ExrFormatError(f"{name}: not a BRDF table EXR (brdfFormat is {header.get('brdfFormat')!r}, expected {FORMAT!r})")
    try:
        shape = check_shape(np.asarray(header.get("brdfShape")).tolist())
        theta_h = check_mapping(header.get("brdfThetaHalf"))
    except ValueError as e:
        raise ExrFormatError(f"{name}: bad table header: {e}") from None
    (x0, y0), (x1, y1) = (np.asarray(a).tolist() for a in header["dataWindow"])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if (width, height) != (shape[2], shape[0] * shape[1]):
        raise ExrFormatError(
            f"{name}: image is {width} x {height}, but brdfShape {list(shape)} needs {shape[2]} x {shape[0] * shape[1]}")
    return _check_rest(name, header, {"shape": shape, "theta_h": theta_h})


def _check_rest(name, header: dict, out: dict) -> dict:
    """The channel list and the JSON and error attributes both layouts share, into ``out``."""
    names = str(header.get("brdfChannels", "")).split(",")
    present = sorted(ch.name for ch in header["channels"])
    if not names or sorted(names) != present:
        raise ExrFormatError(f"{name}: brdfChannels {names} does not match the image channels {present}")
    out["names"] = names
    for key in ("brdfSource", "brdfErrorInfo", "brdfWavelengths"):
        if key in header:
            try:
                out[key] = json.loads(header[key])
            except (TypeError, json.JSONDecodeError):
                raise ExrFormatError(f"{name}: header attribute {key} is not valid JSON") from None
    if "brdfError" in header:
        out["brdfError"] = float(header["brdfError"])
    return out


def _check_header4d(name, header: dict) -> dict:
    """The attributes of an anisotropic table, checked against each other and the image
    size before any pixel is decoded (the decoded size was bounded by check_file)."""
    from .table4d import check_shape4, check_symmetry

    try:
        raw = header.get("brdfShape")
        shape = check_shape4(json.loads(raw) if isinstance(raw, str) else raw, "brdfShape")
        theta_h = check_mapping(header.get("brdfThetaHalf"), "brdfThetaHalf")
        symmetry = check_symmetry(header.get("brdfSymmetry"), "brdfSymmetry")
    except (ValueError, TypeError) as e:
        raise ExrFormatError(f"{name}: bad 4D table header: {e}") from None
    if header.get("brdfAxes") != AXES_4D:
        raise ExrFormatError(f"{name}: bad 4D table header: brdfAxes is {header.get('brdfAxes')!r}, "
                             f"expected {AXES_4D!r}")
    isotropic = header.get("brdfIsotropic")
    if isotropic not in (0, 1) or isinstance(isotropic, bool):
        raise ExrFormatError(f"{name}: bad 4D table header: brdfIsotropic is {isotropic!r}, expected 0 or 1")
    (x0, y0), (x1, y1) = (np.asarray(a).tolist() for a in header["dataWindow"])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    nh, nph, nd, npd = shape
    if (width, height) != (npd, nh * nph * nd):
        raise ExrFormatError(f"{name}: image is {width} x {height}, but brdfShape {list(shape)} needs "
                             f"{npd} x {nh * nph * nd}")
    return _check_rest(name, header, {"shape": shape, "theta_h": theta_h, "symmetry": symmetry,
                                      "isotropic": bool(isotropic)})


def read(path, interpolation: str = "linear", name: str | None = None, **limit_kw) -> HalfAngleTable:
    """Load a table EXR written by :func:`write` (or any tool following the layout).

    ``name`` (default: the path) is how errors name the file; the header is checked
    against the limits (keyword arguments of :func:`check_layout`) before any pixel is
    decoded.
    """
    path = os.fspath(path)
    name = path if name is None else name
    info = read_header(path, name, **limit_kw)
    channels = _decode(path, name)
    values = np.empty(tuple(info["shape"]) + (len(info["names"]),))
    for c, ch in enumerate(info["names"]):
        px = np.asarray(channels[ch].pixels)
        if px.dtype != np.float32:
            raise ExrFormatError(f"{name}: channel {ch} is {px.dtype}, expected FLOAT (float32)")
        values[..., c] = px.reshape(info["shape"])
    if not np.all(np.isfinite(values)):
        raise ExrFormatError(f"{name}: invalid content: NaN or infinite values")
    wavelengths = info.get("brdfWavelengths")
    if wavelengths is not None and len(wavelengths) != values.shape[3]:
        raise ExrFormatError(f"{name}: {len(wavelengths)} wavelengths for {values.shape[3]} channels")
    error = info.get("brdfErrorInfo")
    if error is None and "brdfError" in info:
        error = {"value": info["brdfError"]}
    source = info.get("brdfSource")
    if "symmetry" in info:
        from .table4d import AnisotropicTable

        return AnisotropicTable(values, theta_h=info["theta_h"], symmetry=info["symmetry"],
                                interpolation=interpolation, wavelengths=wavelengths,
                                source=source if isinstance(source, dict) else {}, error=error, path=path,
                                isotropic=info["isotropic"])
    return HalfAngleTable(values, theta_h=info["theta_h"], interpolation=interpolation,
                          wavelengths=wavelengths, source=source if isinstance(source, dict) else {},
                          error=error, path=path)


def _decode(path: str, name: str) -> dict:
    """The pixels of every channel (the one place that decompresses)."""
    import OpenEXR

    try:
        return OpenEXR.File(path, separate_channels=True).channels()
    except Exception as e:
        raise ExrFormatError(f"{name}: cannot read pixels: {_without(e, path, name)}") from None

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
"""

from __future__ import annotations

import json
import os

import numpy as np

from .table import HalfAngleTable, check_mapping, check_shape

FORMAT = "brdf-table/1"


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

    nh, nd, npd = table.shape
    names = channel_names(table)
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "brdfFormat": FORMAT,
        "brdfShape": np.array([nh, nd, npd], dtype=np.int32),
        "brdfThetaHalf": table.theta_h,
        "brdfChannels": ",".join(names),
        "units": "1/sr",
        "brdfSource": table.source_json(),
    }
    if table.wavelengths is not None:
        header["brdfWavelengths"] = json.dumps([float(w) for w in table.wavelengths])
    if table.error is not None:
        header["brdfError"] = float(table.error["value"])
        header["brdfErrorInfo"] = json.dumps(table.error, sort_keys=True)
    channels = {
        name: np.ascontiguousarray(table.values[..., c].reshape(nh * nd, npd), dtype=np.float32)
        for c, name in enumerate(names)
    }
    OpenEXR.File(header, channels).write(os.fspath(path))


def read_header(path) -> dict:
    """The header attributes of a table EXR (checked), without reading pixels."""
    import OpenEXR

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ExrFormatError(f"{path}: no such file")
    try:
        header = OpenEXR.File(path, header_only=True).header()
    except Exception as e:  # the binding raises RuntimeError for any damage
        raise ExrFormatError(f"{path}: not a readable OpenEXR file: {e}") from None
    return _check_header(path, header)


def _check_header(path, header: dict) -> dict:
    if header.get("brdfFormat") != FORMAT:
        raise ExrFormatError(f"{path}: not a BRDF table EXR (brdfFormat is {header.get('brdfFormat')!r}, expected {FORMAT!r})")
    try:
        shape = check_shape(np.asarray(header.get("brdfShape")).tolist())
        theta_h = check_mapping(header.get("brdfThetaHalf"))
    except ValueError as e:
        raise ExrFormatError(f"{path}: bad table header: {e}") from None
    (x0, y0), (x1, y1) = (np.asarray(a).tolist() for a in header["dataWindow"])
    width, height = x1 - x0 + 1, y1 - y0 + 1
    if (width, height) != (shape[2], shape[0] * shape[1]):
        raise ExrFormatError(
            f"{path}: image is {width} x {height}, but brdfShape {list(shape)} needs {shape[2]} x {shape[0] * shape[1]}")
    names = str(header.get("brdfChannels", "")).split(",")
    present = sorted(ch.name for ch in header["channels"])
    if not names or sorted(names) != present:
        raise ExrFormatError(f"{path}: brdfChannels {names} does not match the image channels {present}")
    out = {"shape": shape, "theta_h": theta_h, "names": names}
    for key in ("brdfSource", "brdfErrorInfo", "brdfWavelengths"):
        if key in header:
            try:
                out[key] = json.loads(header[key])
            except (TypeError, json.JSONDecodeError):
                raise ExrFormatError(f"{path}: header attribute {key} is not valid JSON") from None
    if "brdfError" in header:
        out["brdfError"] = float(header["brdfError"])
    return out


def read(path, interpolation: str = "linear") -> HalfAngleTable:
    """Load a table EXR written by :func:`write` (or any tool following the layout)."""
    import OpenEXR

    path = os.fspath(path)
    info = read_header(path)
    try:
        f = OpenEXR.File(path, separate_channels=True)
        channels = f.channels()
    except Exception as e:
        raise ExrFormatError(f"{path}: cannot read pixels: {e}") from None
    nh, nd, npd = info["shape"]
    values = np.empty((nh, nd, npd, len(info["names"])))
    for c, name in enumerate(info["names"]):
        px = np.asarray(channels[name].pixels)
        if px.dtype != np.float32:
            raise ExrFormatError(f"{path}: channel {name} is {px.dtype}, expected FLOAT (float32)")
        values[..., c] = px.reshape(nh, nd, npd)
    if not np.all(np.isfinite(values)):
        raise ExrFormatError(f"{path}: invalid content: NaN or infinite values")
    wavelengths = info.get("brdfWavelengths")
    if wavelengths is not None and len(wavelengths) != values.shape[3]:
        raise ExrFormatError(f"{path}: {len(wavelengths)} wavelengths for {values.shape[3]} channels")
    error = info.get("brdfErrorInfo")
    if error is None and "brdfError" in info:
        error = {"value": info["brdfError"]}
    source = info.get("brdfSource")
    return HalfAngleTable(values, theta_h=info["theta_h"], interpolation=interpolation,
                          wavelengths=wavelengths, source=source if isinstance(source, dict) else {},
                          error=error, path=path)

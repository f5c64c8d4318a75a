"""What the sync and async clients share: request building and answer checking."""

from __future__ import annotations

from urllib.parse import quote as _quote

import numpy as np

from . import wire
from .errors import from_response

RETRIES = 3
BACKOFF_S = 0.1


def headers(token: str | None) -> dict[str, str]:
    h = {"Accept": "application/json"}
    if token:
        h["Authorization"] = f"Bearer {token}"
    return h


def quote(material: str) -> str:
    """A material id as one path segment."""
    return _quote(str(material), safe="")


def query_sides(op: str, a, b) -> tuple[np.ndarray, np.ndarray, int]:
    """The two checked sides of a query (``wi, wo``, or ``wo, u`` for sample) and its rows."""
    return wire.sides(a, b, ("wo", "u") if op == "sample" else ("wi", "wo"))


def query_path(material: str, op: str) -> str:
    return f"/v1/materials/{quote(material)}/{op}"


def check(response):
    if response.status_code >= 400:
        raise from_response(response)
    return response


def table_params(format: str, shape) -> dict:
    params = {"format": format}
    if shape is not None:
        params["shape"] = ",".join(str(int(s)) for s in shape)
    return params


def create_request(material_id: str, spec, file, filename, description: str) -> dict:
    """Keyword arguments of the httpx request creating a material from a spec or a file."""
    if (spec is None) == (file is None):
        raise ValueError("give exactly one of spec or file")
    if spec is not None:
        return {"json": {"id": material_id, "spec": spec, "description": description}}
    if isinstance(file, (bytes, bytearray)):
        data = bytes(file)
    elif hasattr(file, "read"):
        data = file.read()
    else:
        with open(file, "rb") as fh:
            data = fh.read()
        filename = filename or str(file)
    name = (filename or "upload").replace("\\", "/").rsplit("/", 1)[-1]
    return {"data": {"id": material_id, "description": description},
            "files": {"file": (name, data, "application/octet-stream")}}


def scene_body(materials, needs, channels) -> dict:
    return {"materials": list(materials), "needs": list(needs),
            "channels": channels if isinstance(channels, str) else [float(c) for c in channels]}

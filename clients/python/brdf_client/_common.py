"""What the sync and async clients share: request building, the retry policy's figures,
and reading an answer no further than the request allows.

On top of what urllib3 checks, an answer is refused
(:class:`~brdf_client.errors.ProtocolError`) when its framing is ambiguous
(``Content-Length`` beside ``Transfer-Encoding``, RFC 9112 section 6.3, or a transfer
coding other than ``chunked``), when it is coded (the client asks for ``identity``), when
it is an interim answer other than ``100 Continue`` (urllib3 reads no final answer after
one), when a query's answer is not exactly the rows asked for, and when any other answer
(the catalog, a table file) declares or runs past the client's ``max_answer_mb``
(:data:`ANSWER_LIMIT` by default: the server's own default bound on an answer); an error
body is read no further than :data:`ERROR_BODY_LIMIT`.
"""

from __future__ import annotations

import json
from urllib.parse import quote as _quote
from urllib.parse import urlsplit

import numpy as np
import urllib3

from . import wire
from .errors import ProtocolError, from_answer

RETRIES = 3
BACKOFF_S = 0.1
#: most bytes of an error answer's body that are read (the rest is left unread)
ERROR_BODY_LIMIT = 1 << 20
#: most bytes of an answer other than a query's (catalog, table file), unless the client is
#: given another ``max_answer_mb``: the server's default ``BRDF_MAX_ANSWER_MB`` (256)
ANSWER_LIMIT = 256 << 20


def answer_limit(max_answer_mb) -> int:
    """Bytes of ``max_answer_mb`` (a positive number of MiB); ValueError otherwise."""
    try:
        mb = float(max_answer_mb)
    except (TypeError, ValueError):
        raise ValueError(f"max_answer_mb must be a number of MiB, not {max_answer_mb!r:.40}") from None
    if not mb > 0 or mb == float("inf"):
        raise ValueError(f"max_answer_mb must be positive and finite, not {max_answer_mb!r:.40}")
    return max(1, int(mb * (1 << 20)))


def base_url(url: str) -> str:
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise ValueError(f"url {url!r}: expected http://host[:port] or https://host[:port]")
    return url.rstrip("/")


def headers(token: str | None) -> dict[str, str]:
    h = {"Accept": "application/json", "Accept-Encoding": "identity"}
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


def rows_headers(rows: int) -> dict[str, str]:
    """Headers of a query of ``rows`` rows; the length is given, so that a body sent from
    an iterator is framed by it rather than chunked (urllib3 keeps an explicit
    ``Content-Length``)."""
    return {"Content-Type": wire.MEDIA_TYPE, "Content-Length": str(rows * wire.ROW_BYTES)}


def declared_length(headers) -> int | None:
    """The body length an answer's ``headers`` declare (None when chunked or delimited by
    the connection closing), after the framing checks urllib3 does not make."""
    lengths, codings = headers.getlist("content-length"), headers.getlist("transfer-encoding")
    if codings and lengths:
        raise ProtocolError("answer framed by both Transfer-Encoding and Content-Length (RFC 9112, 6.3)")
    if codings and [c.strip().lower() for c in codings] != ["chunked"]:
        raise ProtocolError(f"answer in a transfer coding other than chunked: {codings!r:.60}")
    coding = headers.get("content-encoding", "identity")
    if coding.strip().lower() != "identity":
        raise ProtocolError(f"answer in a content coding that was not asked for: {coding!r:.40}")
    if not lengths:
        return None
    if len(lengths) != 1 or not lengths[0].isascii() or not lengths[0].isdigit():
        raise ProtocolError(f"malformed Content-Length: {lengths!r:.80}")
    return int(lengths[0])


class Reading:
    """How one answer is read, once its head has come.

    An error answer (status >= 400) is kept up to :data:`ERROR_BODY_LIMIT` bytes. A query's
    answer, when ``slot(headers, declared_length)`` is given, is checked against the rows
    sent and read straight into the memory that slot returns, and may not run past it.
    Any other answer is kept whole if it is at most ``limit`` bytes, and refused before its
    body is read when it declares more.
    """

    def __init__(self, response: urllib3.BaseHTTPResponse, method: str, path: str, slot=None,
                 limit: int = ANSWER_LIMIT):
        self.status, self.method, self.path, self.limit = response.status, method, path, int(limit)
        declared = declared_length(response.headers)
        self.into = None
        if self.status < 400 and slot is None and declared is not None and declared > self.limit:
            raise ProtocolError(f"{method} {path}: an answer of {declared} bytes, over the client's "
                                f"limit of {self.limit} (max_answer_mb)")
        if 100 <= self.status < 200:
            raise ProtocolError(f"{method} {path}: an interim answer {self.status} (no final answer is read after it)")
        if self.status < 400 and slot is not None:
            if self.status != 200:
                raise ProtocolError(f"{method} {path}: a query answered {self.status}")
            self.into = slot(response.headers, declared)

    def read(self, response: urllib3.BaseHTTPResponse) -> bytes:
        """The body kept (empty for a query's answer, which is in its slot); raises the
        error of an error answer, or :class:`ProtocolError` for a query's answer of other
        than its slot's length."""
        if self.into is not None:
            got, size = 0, len(self.into)
            while got < size and (n := response.readinto(self.into[got:])):
                got += n
            if got < size:
                raise ProtocolError(f"{self.method} {self.path}: answer of {got} bytes, {size} expected")
            if response.read(1):
                raise ProtocolError(f"{self.method} {self.path}: answer longer than the {size} bytes of the rows sent")
            return b""
        if self.status < 400:
            kept = response.read(self.limit)
            if len(kept) == self.limit and response.read(1):
                raise ProtocolError(f"{self.method} {self.path}: an answer over the client's limit of "
                                    f"{self.limit} bytes (max_answer_mb)")
            return kept
        kept = response.read(ERROR_BODY_LIMIT)
        cut = len(kept) == ERROR_BODY_LIMIT and bool(response.read(1))
        raise from_answer(self.status, kept, self.method, self.path, cut)


def json_body(value) -> dict:
    """Keyword arguments of a request whose body is ``value`` as JSON."""
    return {"body": lambda: json.dumps(value).encode(), "headers": {"Content-Type": "application/json"}}


def table_params(format: str, shape) -> dict:
    params = {"format": format}
    if shape is not None:
        params["shape"] = ",".join(str(int(s)) for s in shape)
    return params


def create_request(material_id: str, spec, file, filename, description: str) -> dict:
    """Keyword arguments of the request creating a material from a spec or a file."""
    if (spec is None) == (file is None):
        raise ValueError("give exactly one of spec or file")
    if spec is not None:
        return json_body({"id": material_id, "spec": spec, "description": description})
    if isinstance(file, (bytes, bytearray)):
        data = bytes(file)
    elif hasattr(file, "read"):
        data = file.read()
    else:
        with open(file, "rb") as fh:
            data = fh.read()
        filename = filename or str(file)
    name = (filename or "upload").replace("\\", "/").rsplit("/", 1)[-1]
    body, content_type = urllib3.encode_multipart_formdata(
        {"id": material_id, "description": description, "file": (name, data, "application/octet-stream")})
    return {"body": lambda: body, "headers": {"Content-Type": content_type}}


def scene_body(materials, needs, channels) -> dict:
    return {"materials": list(materials), "needs": list(needs),
            "channels": channels if isinstance(channels, str) else [float(c) for c in channels]}


def write_table(data: bytes, path) -> bytes:
    if path is not None:
        with open(path, "wb") as fh:
            fh.write(data)
    return data

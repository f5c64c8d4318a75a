"""What the sync and async clients share: request building, the retry policy, and reading
an answer no further than the request allows.

Both clients speak HTTP through httpx, which honours the proxy settings of the
environment (``HTTP_PROXY``, ``HTTPS_PROXY``, ``ALL_PROXY``, ``NO_PROXY``) and keeps
connections alive in its pool. On top of what httpx checks, an answer is refused
(:class:`~brdf_client.errors.ProtocolError`) when its framing is ambiguous
(``Content-Length`` beside ``Transfer-Encoding``, RFC 9112 section 6.3), when it is coded
(the client asks for ``identity``), when a query's answer is not exactly the rows asked
for, and an error body is read no further than :data:`ERROR_BODY_LIMIT`. An answer left
unread is closed with its connection, which httpx then does not reuse.
"""

from __future__ import annotations

from urllib.parse import quote as _quote
from urllib.parse import urlsplit

import httpx
import numpy as np

from . import wire
from .errors import ProtocolError, TransportError, from_answer

RETRIES = 3
BACKOFF_S = 0.1
#: most bytes of an error answer's body that are read (the rest is left unread)
ERROR_BODY_LIMIT = 1 << 20

#: httpx errors after which any request is sent again: the connection was refused
_REFUSED = (httpx.ConnectError, httpx.ConnectTimeout)
#: and after which a query (pure) is: the connection dropped before the answer was whole,
#: as a kept-alive connection the server has closed does
_DROPPED = (httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError)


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


def backoff(error: httpx.TransportError, attempt: int, retries: int, retry_all: bool, method: str,
            path: str) -> float:
    """Seconds to wait before sending a request again after httpx's ``error`` on attempt
    ``attempt`` (0 first); raises the client's error when it is not sent again."""
    again = isinstance(error, _REFUSED) or (retry_all and isinstance(error, _DROPPED))
    if again and attempt < retries:
        return BACKOFF_S * 2**attempt
    kind = ProtocolError if isinstance(error, httpx.ProtocolError) else TransportError
    raise kind(f"{method} {path}: {error!r}") from error


def quote(material: str) -> str:
    """A material id as one path segment."""
    return _quote(str(material), safe="")


def query_sides(op: str, a, b) -> tuple[np.ndarray, np.ndarray, int]:
    """The two checked sides of a query (``wi, wo``, or ``wo, u`` for sample) and its rows."""
    return wire.sides(a, b, ("wo", "u") if op == "sample" else ("wi", "wo"))


def query_path(material: str, op: str) -> str:
    return f"/v1/materials/{quote(material)}/{op}"


def rows_headers(rows: np.ndarray) -> dict[str, str]:
    """Headers of a query whose body is ``rows``; the length is given, so that a body sent
    from an iterator is framed by it rather than chunked (httpx keeps an explicit
    ``Content-Length``, encode/httpx#1170)."""
    return {"Content-Type": wire.MEDIA_TYPE, "Content-Length": str(rows.nbytes)}


def declared_length(response: httpx.Response) -> int | None:
    """The body length an answer declares (None when chunked or delimited by the connection
    closing), after the framing checks httpx does not make."""
    h = response.headers
    lengths = h.get_list("content-length")
    if "transfer-encoding" in h and lengths:
        raise ProtocolError("answer framed by both Transfer-Encoding and Content-Length (RFC 9112, 6.3)")
    if h.get("content-encoding", "identity").strip().lower() != "identity":
        raise ProtocolError(f"answer in a content coding that was not asked for: {h['content-encoding']!r:.40}")
    if not lengths:
        return None
    if len(lengths) != 1 or not lengths[0].isascii() or not lengths[0].isdigit():
        raise ProtocolError(f"malformed Content-Length: {lengths!r:.80}")
    return int(lengths[0])


class Reading:
    """One answer while its body arrives.

    An error answer (status >= 400) is kept up to :data:`ERROR_BODY_LIMIT` bytes. A query's
    answer, when ``slot(headers, declared_length)`` is given, is checked against the rows
    sent and written straight into the memory that slot returns, and may not run past it.
    Any other answer is kept whole. :meth:`feed` returns False when no more is to be read.
    """

    def __init__(self, response: httpx.Response, slot=None):
        self.status = response.status_code
        self.method, self.path = response.request.method, response.request.url.path
        declared = declared_length(response)
        self.got, self.cut = 0, False
        self.kept, self.limit, self.into = bytearray(), None, None
        if self.status >= 400:
            self.limit = ERROR_BODY_LIMIT
        elif slot is not None:
            if self.status != 200:
                raise ProtocolError(f"{self.method} {self.path}: a query answered {self.status}")
            self.into = slot(response.headers, declared)

    def feed(self, chunk: bytes) -> bool:
        end = self.got + len(chunk)
        if self.into is not None:
            if end > len(self.into):
                raise ProtocolError(f"{self.method} {self.path}: answer longer than the {len(self.into)} "
                                    f"bytes of the rows sent")
            self.into[self.got:end] = chunk
        elif self.limit is not None and end > self.limit:
            self.kept += chunk[:self.limit - self.got]
            self.got, self.cut = self.limit, True
            return False
        else:
            self.kept += chunk
        self.got = end
        return True

    def result(self) -> bytes:
        """The body kept (empty for a query's answer, which is in its slot); raises the
        error of an error answer, or :class:`ProtocolError` for a query's answer cut short."""
        if self.status >= 400:
            raise from_answer(self.status, bytes(self.kept), self.method, self.path, self.cut)
        if self.into is not None and self.got != len(self.into):
            raise ProtocolError(f"{self.method} {self.path}: answer of {self.got} bytes, "
                                f"{len(self.into)} expected")
        return bytes(self.kept)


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


def write_table(data: bytes, path) -> bytes:
    if path is not None:
        with open(path, "wb") as fh:
            fh.write(data)
    return data

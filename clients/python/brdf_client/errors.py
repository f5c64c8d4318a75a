"""Exceptions raised by the clients."""

from __future__ import annotations

import json


class BRDFError(Exception):
    """Base class of every error the client raises."""


class TransportError(BRDFError):
    """The server could not be reached (after the retries), or a timeout passed."""


class ProtocolError(TransportError):
    """The answer breaks HTTP/1.1 or the wire format: malformed or repeated framing headers,
    more bytes than the request implies, rows or columns other than those asked for."""


class APIError(BRDFError):
    """The server answered with an error; ``status`` and the server's ``detail``."""

    def __init__(self, status: int, detail, method: str = "", path: str = ""):
        self.status, self.detail, self.method, self.path = status, detail, method, path
        super().__init__(f"{method} {path}: {status}: {detail}".strip())


class NotFoundError(APIError):
    """404: no such material."""


def from_answer(status: int, content: bytes, method: str = "", path: str = "", cut: bool = False) -> APIError:
    """The error of an answer with ``status`` >= 400 and body ``content`` (the first bytes
    of a longer body when ``cut``)."""
    text = content.decode("utf-8", "replace")
    try:
        body = json.loads(text)
        detail = body.get("detail", text) if isinstance(body, dict) else text
    except ValueError:
        detail = text
    if cut:
        detail = f"{detail} [error body cut at {len(content)} bytes]"
    cls = NotFoundError if status == 404 else APIError
    return cls(status, detail, method, path)

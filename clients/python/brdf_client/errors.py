"""Exceptions raised by the clients."""

from __future__ import annotations

import json


class BRDFError(Exception):
    """Base class of every error the client raises."""


class TransportError(BRDFError):
    """The server could not be reached (after the retries)."""


class APIError(BRDFError):
    """The server answered with an error; ``status`` and the server's ``detail``."""

    def __init__(self, status: int, detail, method: str = "", path: str = ""):
        self.status, self.detail, self.method, self.path = status, detail, method, path
        super().__init__(f"{method} {path}: {status}: {detail}".strip())


class NotFoundError(APIError):
    """404: no such material."""


def from_answer(status: int, content: bytes, method: str = "", path: str = "") -> APIError:
    """The error of an answer with ``status`` >= 400 and body ``content``."""
    text = content.decode("utf-8", "replace")
    try:
        body = json.loads(text)
        detail = body.get("detail", text) if isinstance(body, dict) else text
    except ValueError:
        detail = text
    cls = NotFoundError if status == 404 else APIError
    return cls(status, detail, method, path)


def from_response(response) -> APIError:
    """The error of an httpx response."""
    return from_answer(response.status_code, response.content, response.request.method,
                       response.request.url.path)

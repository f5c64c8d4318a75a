"""Client for the BRDF service (HTTP, binary transport).

>>> from brdf_client import Client
>>> with Client("http://127.0.0.1:8000") as c:
...     f = c.eval("gold", wi, wo)            # (N, C) float32, 1/sr
...     f, p = c.eval_pdf("gold", wi, wo)     # both in one round trip
...     s = c.sample("gold", wo, u)           # Sample(wi, pdf, weight)

Directions are in the local shading frame (normal +z, tangent +x), ``wi`` towards the
light, ``wo`` towards the viewer. :class:`AsyncClient` has the same methods as coroutines.
"""

from ._async import AsyncClient
from ._sync import Client
from .errors import APIError, BRDFError, NotFoundError, ProtocolError, TransportError
from .wire import Sample

__all__ = ["APIError", "AsyncClient", "BRDFError", "Client", "NotFoundError", "ProtocolError", "Sample",
           "TransportError"]

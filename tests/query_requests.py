"""Query requests to the service's query routes, every kind of success and error:
(material, operation, query string, body, headers) against the materials of
:func:`catalog` (ids ``white`` and ``ggx``; other ids are unknown or invalid)."""

from __future__ import annotations

import json

import numpy as np

from brdf.service.app import create_app
from brdf.service.catalog import Catalog
from brdf.service.deps import get_catalog, get_settings
from brdf.service.settings import Settings

OCTET = {"Content-Type": "application/octet-stream"}
JSON = {"Content-Type": "application/json"}


def catalog() -> Catalog:
    return Catalog([
        {"id": "white", "spec": {"model": "lambert", "albedo": 0.8}},
        {"id": "ggx", "spec": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Au"}},
    ])


def service_app(max_batch: int = 64):
    """The service over :func:`catalog` with small limits (``max_batch`` rows, 10 KB of
    JSON)."""
    settings = Settings(builtin=False, max_batch=max_batch, max_json_mb=0.01)
    cat = catalog()
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_settings] = lambda: settings
    app.dependency_overrides[get_catalog] = lambda: cat
    app.state.catalog = cat
    return app


def rows(rng, n, cols=6):
    a = rng.normal(size=(n, cols))
    a[:, 2] = np.abs(a[:, 2])
    a[:, 5] = np.abs(a[:, 5]) if cols == 6 else a[:, 5]
    return a.astype("<f4")


def requests() -> list:
    rng = np.random.default_rng(3)
    one = {"wi": [[0.3, 0.1, 0.9]], "wo": [[-0.2, 0.4, 0.8]]}
    uni = np.concatenate([rows(rng, 9)[:, :3], rng.random((9, 3)).astype("<f4")], axis=1)
    reqs = []
    for mat in ("white", "ggx", "nope", "bad id!", "x" * 65):
        for op in ("eval", "pdf", "eval_pdf"):
            reqs += [(mat, op, "", rows(rng, 7).tobytes(), OCTET),
                     (mat, op, "", json.dumps(one).encode(), JSON)]
        reqs += [(mat, "sample", "", uni.tobytes(), OCTET),
                 (mat, "sample", "", json.dumps({"wo": [[0, 0.2, 1]], "seed": 5, "count": 3}).encode(), JSON)]
    bad = [
        ("ggx", "eval", "cosine=true", rows(rng, 5).tobytes(), OCTET),
        ("ggx", "eval", "cosine=FALSE", json.dumps(one).encode(), JSON),
        ("ggx", "eval", "cosine=maybe", json.dumps(one).encode(), JSON),
        ("ggx", "eval", "cosine=1&cosine=0", json.dumps(one).encode(), JSON),
        ("ggx", "eval", "other=1", json.dumps(one).encode(), JSON),
        ("ggx", "pdf", "cosine=true", json.dumps(one).encode(), JSON),
        ("ggx", "eval_pdf", "cosine=true", rows(rng, 5).tobytes(), OCTET),
        ("ggx", "eval_pdf", "cosine=yes", json.dumps(one).encode(), JSON),
        ("ggx", "eval", "", b"\x00" * 25, OCTET),                       # not whole rows
        ("ggx", "eval", "", rows(rng, 65).tobytes(), OCTET),           # over max_batch
        ("ggx", "eval", "", b"{", JSON),                                # JSON syntax
        ("ggx", "eval", "", json.dumps({"wi": [[0, 0, 1]]}).encode(), JSON),
        ("ggx", "eval", "", json.dumps({**one, "extra": 1}).encode(), JSON),
        ("ggx", "eval", "", json.dumps({"wi": [[0, 0, 1]] * 2, "wo": [[0, 0, 1]] * 3}).encode(), JSON),
        ("ggx", "eval", "", b"x" * 20000, JSON),                        # over max_json_mb
        ("ggx", "eval", "", b"x", {"Content-Type": "text/plain"}),
        ("ggx", "eval", "", json.dumps(one).encode(), {"Content-Type": "application/json; charset=utf-8"}),
        ("ggx", "eval", "", json.dumps(one).encode(), {}),
        ("ggx", "sample", "", json.dumps({"wo": [[0, 0, 1]] * 2, "seed": 1, "count": 3}).encode(), JSON),
        ("ggx", "sample", "", json.dumps({"wo": [[0, 0, 1]], "seed": 1, "count": 65}).encode(), JSON),
        ("ggx", "sample", "", json.dumps({"wo": [[0, 0, 1]], "u": [[0.5, 0.5, 0.5]], "seed": 1}).encode(), JSON),
        ("ggx", "eval", "", np.array([[np.nan, 0, 1, 0, 0, 1], [0, 0, 0, 0, 0, 1]], "<f4").tobytes(), OCTET),
    ]
    return reqs + bad

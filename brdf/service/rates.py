"""Rates of the representation ladder's rungs over HTTP (``brdf tradeoff --service``).

The ladder (:mod:`brdf.tabulate.ladder`) lives in the tabulate layer and does not know the
service; the ``brdf`` command and the benchmark register :func:`measure_service` with it
(:func:`brdf.tabulate.ladder.register_service_rates`). Each rung is served by one ``brdf
serve`` subprocess on a free loopback port (:func:`brdf.service.testing.running_server`) whose
catalog holds every rung by its saved file or spec, and queried with ``brdf_client.Client`` in
binary, ``SERVICE_BATCH``-row requests, ``SERVICE_CONCURRENCY`` in flight.
"""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np

from brdf.tabulate import metrics

from .testing import running_server

#: rows per request over the service, and requests in flight
SERVICE_BATCH = 65536
SERVICE_CONCURRENCY = 2


def served_difference(client, material_id, brdf, wi, wo) -> float:
    """Largest |f_served - f| / max |f| over the pairs (the wire carries float32 directions,
    so the in-process side is evaluated on the same rounded directions): how far the served
    representation is from the one measured in-process."""
    wi32, wo32 = (np.asarray(a, np.float32).astype(np.float64) for a in (wi, wo))
    f = brdf.eval(wi32, wo32)
    served = np.asarray(client.eval(material_id, wi32, wo32), dtype=np.float64)
    scale = float(np.max(np.abs(f))) or 1.0
    return float(np.max(np.abs(served - f))) / scale


def measure_service(built, n: int, repeats: int, timer, seed: int, say=lambda text: None,
                    timeout: float = 600.0) -> None:
    """Rates of every built rung over HTTP. ``built`` holds ``(RungResult, service spec,
    brdf)``; each result with a spec gets ``service = {"eval", "pdf", "sample"}`` in queries
    per second (``timer(fn, repeats)`` seconds for ``n`` queries) and ``"eval_difference"``
    (:func:`served_difference`: a check that the server holds the representation measured)."""
    from brdf_client import Client

    entries = [{"id": f"rung-{k}", "spec": spec, "description": res.name}
               for k, (res, spec, _) in enumerate(built) if spec is not None]
    if not entries:
        return
    n = max(n, SERVICE_CONCURRENCY * SERVICE_BATCH)  # at least one full batch per request in flight
    wi, wo = metrics.random_pairs(n, seed=seed)
    u = np.random.default_rng(seed).random((n, 3))
    with tempfile.TemporaryDirectory(prefix="brdf-ladder-serve-") as folder:
        catalog = os.path.join(folder, "catalog.json")
        with open(catalog, "w", encoding="utf-8") as f:
            json.dump(entries, f)
        with running_server(["--no-builtin", "--catalog", catalog], timeout=timeout) as server, \
                Client(server.url, chunk_rows=SERVICE_BATCH, concurrency=SERVICE_CONCURRENCY,
                       timeout=300) as client:
            for k, (res, spec, brdf) in enumerate(built):
                if spec is None:
                    continue
                mid = f"rung-{k}"
                say(f"service: {res.name}")
                res.service = {
                    "eval": n / timer(lambda: client.eval(mid, wi, wo), repeats),
                    "pdf": n / timer(lambda: client.pdf(mid, wi, wo), repeats),
                    "sample": n / timer(lambda: client.sample(mid, wo, u), repeats),
                    "eval_difference": served_difference(client, mid, brdf, wi[:4096], wo[:4096]),
                }

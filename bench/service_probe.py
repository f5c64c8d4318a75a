"""One version's side of the service A/B (:mod:`bench.service`), run as a script in a process
of its own, so that each version is measured with its own client and its own models.

``python bench/service_probe.py MODELS URL SEED N`` with that version's packages first on
``PYTHONPATH`` (``MODELS``: the module of its models, ``brdf.models`` or, before the
``brdf`` namespace, ``models``; ``URL``: its server; ``N``: pairs per measurement). It
reads one JSON command per line on stdin, ``{"material": ID, "spec": SPEC, "batch": ROWS}``,
and answers one JSON line: ``{"local_s": ..., "service_s": ...}``, the seconds of the
model's ``eval`` in this process over the N pairs in batches of ``batch`` (the faster of one
call per batch and one call over all) and of one ``brdf_client.Client.eval`` over the N pairs
(split by the client into ``batch``-pair requests, 2 in flight).
"""

from __future__ import annotations

import ctypes
import importlib
import json
import sys
import time

import numpy as np


def _keep_freed_memory() -> None:
    """glibc's mmap and trim thresholds as the servers set them (no page faults per batch)."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 64 << 20)
        libc.mallopt(-1, 128 << 20)
    except (OSError, AttributeError):
        pass


def _hemisphere(rng, n):
    z = rng.random(n)
    phi = 2 * np.pi * rng.random(n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def main(argv) -> int:
    models_name, url, seed, n = argv[0], argv[1], int(argv[2]), int(argv[3])
    _keep_freed_memory()
    models = importlib.import_module(models_name)
    from brdf_client import Client

    rng = np.random.default_rng(seed)
    wi, wo = _hemisphere(rng, n), _hemisphere(rng, n)
    wi32, wo32 = wi.astype(np.float32).astype(np.float64), wo.astype(np.float32).astype(np.float64)
    clients, brdfs = {}, {}
    for line in sys.stdin:
        cmd = json.loads(line)
        mid, batch = cmd["material"], int(cmd["batch"])
        if batch not in clients:
            clients[batch] = Client(url, chunk_rows=batch, concurrency=2)
        if mid not in brdfs:
            brdfs[mid] = models.from_spec(cmd["spec"])
            brdfs[mid].eval(wi32[:batch], wo32[:batch])
        brdf, client = brdfs[mid], clients[batch]
        spans = [slice(k, min(k + batch, n)) for k in range(0, n, batch)]
        t0 = time.perf_counter()
        for s in spans:
            brdf.eval(wi32[s], wo32[s])
        t1 = time.perf_counter()
        brdf.eval(wi32, wo32)
        t2 = time.perf_counter()
        client.eval(mid, wi, wo)
        t3 = time.perf_counter()
        print(json.dumps({"local_s": min(t1 - t0, t2 - t1), "service_s": t3 - t2}), flush=True)
    for c in clients.values():
        c.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

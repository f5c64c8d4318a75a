"""Prometheus metrics of the service, summed over its worker processes (prometheus_client).

``brdf_http_requests_total{route,method,status}``, ``brdf_http_request_duration_seconds``
(histogram per route), ``brdf_queries_total{op}`` (rows evaluated, sampled, ...),
``brdf_materials``, ``brdf_materials_loaded``, ``brdf_cache_bytes`` and
``brdf_cache_evictions_total``.

Workers: ``brdf serve`` runs prometheus_client's multiprocess mode. It makes a private
folder per server start (:func:`multiprocess_folder`, named by ``PROMETHEUS_MULTIPROC_DIR``,
which every worker inherits and prometheus_client reads when it loads), each worker writes
its counts into files there, and ``/metrics``, whichever worker answers it, adds up every
worker's files; the folder is removed at exit. Loaded materials and cache bytes are summed
over the live workers (each holds its own cache). Without that variable -- an application
made in-process, as in the tests -- each :class:`Metrics` counts on its own.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time

MULTIPROC_ENV = "PROMETHEUS_MULTIPROC_DIR"
BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


@contextlib.contextmanager
def multiprocess_folder():
    """Run the block with ``PROMETHEUS_MULTIPROC_DIR`` naming a fresh private folder
    (removed afterwards, the variable restored); a folder already named there is kept as it
    is (a process manager of the operator's own). Enter it before prometheus_client is
    imported in this process, or before the worker processes start."""
    if os.environ.get(MULTIPROC_ENV):
        yield os.environ[MULTIPROC_ENV]
        return
    folder = tempfile.mkdtemp(prefix="brdf-metrics-")
    os.environ[MULTIPROC_ENV] = folder
    try:
        yield folder
    finally:
        os.environ.pop(MULTIPROC_ENV, None)
        shutil.rmtree(folder, ignore_errors=True)


class Metrics:
    """The service's metrics in a registry of their own (so that every application made in
    one process counts apart)."""

    def __init__(self):
        import prometheus_client as prom

        prom.disable_created_metrics()  # no *_created series beside each counter
        self._prom = prom
        self.multiprocess = bool(os.environ.get(MULTIPROC_ENV))
        r = self.registry = prom.CollectorRegistry()
        self.requests = prom.Counter("brdf_http_requests", "HTTP requests answered.",
                                     ["route", "method", "status"], registry=r)
        self.latency = prom.Histogram("brdf_http_request_duration_seconds", "Request latency.", ["route"],
                                      buckets=BUCKETS, registry=r)
        self.queries = prom.Counter("brdf_queries", "Rows processed by operation.", ["op"], registry=r)
        self.materials = prom.Gauge("brdf_materials", "Materials in the catalog.", registry=r,
                                    multiprocess_mode="livemostrecent")
        self.loaded = prom.Gauge("brdf_materials_loaded", "Materials built and held in memory (all workers).",
                                 registry=r, multiprocess_mode="livesum")
        self.cache_bytes = prom.Gauge("brdf_cache_bytes", "Estimated bytes held by loaded materials (all workers).",
                                      registry=r, multiprocess_mode="livesum")
        self.evictions = prom.Counter("brdf_cache_evictions", "Materials evicted to keep the memory budget.",
                                      registry=r)

    def observe(self, route: str, method: str, status: int, seconds: float) -> None:
        self.requests.labels(route, method, str(status)).inc()
        self.latency.labels(route).observe(seconds)

    def add_queries(self, op: str, rows: int) -> None:
        self.queries.labels(op).inc(rows)

    def cache_changed(self, loaded: int, nbytes: int, evicted: int = 0) -> None:
        """What this worker's cache holds now, and how many materials it just evicted
        (the cache's observer, :attr:`brdf.service.catalog.cache.MemoryCache.on_change`)."""
        self.loaded.set(loaded)
        self.cache_bytes.set(nbytes)
        if evicted:
            self.evictions.inc(evicted)

    def render(self, catalog=None) -> tuple[bytes, str]:
        """The text exposition of every worker's counts, and its content type (this worker's
        catalog gauges read afresh from ``catalog``)."""
        if catalog is not None:
            self.materials.set(len(catalog))
            self.cache_changed(len(catalog.cache), catalog.cache.nbytes())
        registry = self.registry
        if self.multiprocess:
            from prometheus_client import multiprocess

            registry = self._prom.CollectorRegistry()
            multiprocess.MultiProcessCollector(registry)
        return self._prom.generate_latest(registry), self._prom.CONTENT_TYPE_LATEST


class MetricsMiddleware:
    """Pure ASGI middleware: counts every HTTP request by route template and status."""

    def __init__(self, app, metrics: Metrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = [500]

        async def send_wrapper(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            name = getattr(route, "path", None) or "unmatched"
            self.metrics.observe(name, scope.get("method", ""), status[0], time.perf_counter() - t0)

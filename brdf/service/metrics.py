"""Prometheus metrics in the text exposition format (version 0.0.4), kept in-process.

``brdf_http_requests_total{route,method,status}``, ``brdf_http_request_duration_seconds``
(histogram per route), ``brdf_queries_total{op}`` (rows evaluated, sampled, ...),
``brdf_materials_loaded``, ``brdf_cache_bytes`` and ``brdf_cache_evictions_total``. Each
worker process keeps its own counts (a scraper sums over replicas).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict

BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


def _label(value: str) -> str:
    return str(value).replace("\\", "\\\\").replace("\n", "\\n").replace('"', '\\"')


class Metrics:
    def __init__(self):
        self._lock = threading.Lock()
        self.requests = defaultdict(int)                 # (route, method, status) -> count
        self.latency = {}                                # route -> [bucket counts..., sum, count]
        self.queries = defaultdict(int)                  # op -> rows

    def observe(self, route: str, method: str, status: int, seconds: float) -> None:
        with self._lock:
            self.requests[(route, method, status)] += 1
            h = self.latency.get(route)
            if h is None:
                h = self.latency[route] = [0] * len(BUCKETS) + [0.0, 0]
            for i, b in enumerate(BUCKETS):
                if seconds <= b:
                    h[i] += 1
            h[-2] += seconds
            h[-1] += 1

    def add_queries(self, op: str, rows: int) -> None:
        with self._lock:
            self.queries[op] += rows

    def render(self, catalog=None) -> str:
        with self._lock:
            lines = ["# HELP brdf_http_requests_total HTTP requests answered.",
                     "# TYPE brdf_http_requests_total counter"]
            for (route, method, status), n in sorted(self.requests.items()):
                lines.append(f'brdf_http_requests_total{{route="{_label(route)}",method="{method}",'
                             f'status="{status}"}} {n}')
            lines += ["# HELP brdf_http_request_duration_seconds Request latency.",
                      "# TYPE brdf_http_request_duration_seconds histogram"]
            for route, h in sorted(self.latency.items()):
                r = _label(route)
                for b, n in zip(BUCKETS, h):
                    lines.append(f'brdf_http_request_duration_seconds_bucket{{route="{r}",le="{b}"}} {n}')
                lines.append(f'brdf_http_request_duration_seconds_bucket{{route="{r}",le="+Inf"}} {h[-1]}')
                lines.append(f'brdf_http_request_duration_seconds_sum{{route="{r}"}} {h[-2]:.6f}')
                lines.append(f'brdf_http_request_duration_seconds_count{{route="{r}"}} {h[-1]}')
            lines += ["# HELP brdf_queries_total Rows processed by operation.",
                      "# TYPE brdf_queries_total counter"]
            for op, n in sorted(self.queries.items()):
                lines.append(f'brdf_queries_total{{op="{op}"}} {n}')
        if catalog is not None:
            lines += ["# HELP brdf_materials Materials in the catalog.", "# TYPE brdf_materials gauge",
                      f"brdf_materials {len(catalog)}",
                      "# HELP brdf_materials_loaded Materials built and held in memory.",
                      "# TYPE brdf_materials_loaded gauge", f"brdf_materials_loaded {catalog.loaded_count()}",
                      "# HELP brdf_cache_bytes Estimated bytes held by loaded materials.",
                      "# TYPE brdf_cache_bytes gauge", f"brdf_cache_bytes {catalog.cache_bytes()}",
                      "# HELP brdf_cache_evictions_total Materials evicted to keep the memory budget.",
                      "# TYPE brdf_cache_evictions_total counter",
                      f"brdf_cache_evictions_total {catalog.evictions}"]
        return "\n".join(lines) + "\n"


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

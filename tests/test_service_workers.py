"""A real server with 2 worker processes (``brdf serve --workers 2``): ``/metrics`` sums
what every worker counted, whichever worker answers the scrape; the metrics folder of a
server start is private to it and removed at exit."""

from __future__ import annotations

import http.client
import json
import time
from pathlib import Path

import pytest

from brdf.service.testing import metric_values, running_server

pytestmark = pytest.mark.timeout(300)
ROUTE = (("method", "POST"), ("route", "/v1/materials/{material_id}/eval"), ("status", "200"))
#: connections opened, one after the other, until both workers have answered some
MAX_CONNECTIONS = 200


def _serve(tmp_path, env=None):
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps([{"id": "white", "spec": {"model": "lambert"}}]))
    return running_server(["--no-builtin", "--catalog", str(catalog), "--workers", "2"], env=env, timeout=240)


def _post(port: int, rows: int) -> None:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        conn.request("POST", "/v1/materials/white/eval", body=json.dumps({"wi": [[0, 0, 1]] * rows, "wo": [[0, 0, 1]]}),
                     headers={"Content-Type": "application/json"})
        r = conn.getresponse()
        r.read()
        assert r.status == 200
    finally:
        conn.close()


def _scrape(port: int) -> dict:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        conn.request("GET", "/metrics")
        r = conn.getresponse()
        assert r.status == 200
        return metric_values(r.read().decode())
    finally:
        conn.close()


def _per_worker(folder: Path) -> dict[int, float]:
    """Eval requests counted by each process, read from its own counter file."""
    from prometheus_client.multiprocess import MultiProcessCollector

    out = {}
    for path in folder.glob("counter_*.db"):
        pid = int(path.stem.split("_")[1])
        for metric in MultiProcessCollector.merge([str(path)], accumulate=False):
            for s in metric.samples:
                if s.name == "brdf_http_requests_total" and tuple(sorted(s.labels.items())) == ROUTE:
                    out[pid] = out.get(pid, 0) + s.value
    return out


def test_metrics_add_up_the_requests_of_both_workers(tmp_path):
    folder = tmp_path / "metrics"
    folder.mkdir()
    with _serve(tmp_path, env={"PROMETHEUS_MULTIPROC_DIR": str(folder)}) as server:
        port = int(server.url.rsplit(":", 1)[1])
        sent = rows = 0
        while len(_per_worker(folder)) < 2 and sent < MAX_CONNECTIONS:
            sent += 1
            rows += sent % 5 + 1
            _post(port, sent % 5 + 1)  # a new connection each: the kernel hands it to either worker
        # a request is counted once its answer has gone out, so the client may read the
        # answer before the count: wait (bounded) until every answered request is counted
        deadline = time.monotonic() + 30
        while sum(_per_worker(folder).values()) < sent and time.monotonic() < deadline:
            time.sleep(0.05)
        per_worker = _per_worker(folder)
        assert len(per_worker) == 2, f"{sent} connections all answered by one worker"
        for _ in range(4):  # whichever worker answers the scrape, it reports the sum
            got = _scrape(port)
            assert got[("brdf_http_requests_total", ROUTE)] == sent == sum(per_worker.values())
            assert got[("brdf_queries_total", (("op", "eval"),))] == rows
    assert folder.is_dir()  # the operator's folder is left alone


def test_a_server_start_has_a_private_metrics_folder_removed_at_exit(tmp_path, monkeypatch):
    monkeypatch.delenv("PROMETHEUS_MULTIPROC_DIR", raising=False)
    with _serve(tmp_path) as server:
        workers = Path(f"/proc/{server.pid}/task/{server.pid}/children").read_text().split()
        assert workers
        environ = Path(f"/proc/{workers[0]}/environ").read_bytes().split(b"\0")
        folders = [e.split(b"=", 1)[1].decode() for e in environ if e.startswith(b"PROMETHEUS_MULTIPROC_DIR=")]
        assert len(folders) == 1 and Path(folders[0]).is_dir()
        _post(int(server.url.rsplit(":", 1)[1]), 1)
        assert any(Path(folders[0]).glob("counter_*.db"))
    assert not Path(folders[0]).exists()

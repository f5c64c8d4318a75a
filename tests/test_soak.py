"""A soak: normal and hostile clients at once against a real server (``brdf serve
--workers 2``) for :data:`SOAK_S` seconds (``BRDF_SOAK_S`` in the environment; 60 by
default, issue 18).

Normal clients (``brdf_client.Client``, binary transport) evaluate a Lambert material and
a GGX conductor and check every answer: the Lambert against its closed form f = albedo / pi,
the GGX against :func:`brdf.models.from_spec` of the same spec evaluated here on the same
float32 directions. Hostile clients beside them open connections that send nothing,
trickle or stall bodies, send requests over the limits, upload malformed files and
pipeline requests they never read.

Passes when the normal clients saw no error at all, no hostile request was answered 5xx
(but 503 with Retry-After) or left hanging, the two workers are the ones that started,
and each worker's resident memory (``VmRSS``) at the end is within 10 % of its value after
a warm-up of the same mix. The only clock is the soak's length; every wait is a socket
timeout.
"""

from __future__ import annotations

import json
import os
import threading

import numpy as np
import pytest

from brdf import models
from brdf.service.testing import running_server
from brdf_client import Client
from hostile import (Closed, Conn, exr_file, json_query, onnx_loop, query, request, rows_bytes, rss_bytes,
                     upload)

#: seconds of the soak after the warm-up (``BRDF_SOAK_S`` to run it shorter or longer)
SOAK_S = float(os.environ.get("BRDF_SOAK_S", "60"))
#: seconds of the same mix before the workers' memory is taken as the reference
WARMUP_S = min(15.0, max(3.0, SOAK_S / 4))
#: a worker's resident memory may end at most this much above its value after the warm-up
RSS_GROWTH = 0.10
TOKEN = "soak-token"
BODY_TIMEOUT_S = 2
MAX_BATCH = 400_000
ALBEDO = 0.7
SPECS = {"white": {"model": "lambert", "albedo": ALBEDO},
         "gold": {"model": "microfacet", "distribution": "ggx", "alpha": 0.15, "ior": "Au"}}
#: float32 rounding of a float64 value, with one ulp more for the arithmetic
RTOL = 2.0**-22
WAIT_S = 60

pytestmark = pytest.mark.timeout(int(SOAK_S + WARMUP_S) + 300)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    root = tmp_path_factory.mktemp("soak")
    catalog = root / "catalog.json"
    catalog.write_text(json.dumps([{"id": k, "spec": v} for k, v in SPECS.items()]))
    env = {"BRDF_API_TOKEN": TOKEN, "BRDF_BODY_TIMEOUT_S": str(BODY_TIMEOUT_S), "BRDF_MAX_BATCH": str(MAX_BATCH),
           "BRDF_MAX_UPLOAD_MB": "1", "BRDF_DATA_DIR": str(root / "data")}
    with running_server(["--no-builtin", "--catalog", str(catalog), "--workers", "2"], env=env, timeout=240) as s:
        yield s


class Tally:
    """What the clients of one phase saw (appended to from several threads)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.normal_ok = 0
        self.normal_errors: list[str] = []
        self.hostile: dict[str, int] = {}
        self.hostile_errors: list[str] = []

    def ok(self):
        with self.lock:
            self.normal_ok += 1

    def error(self, what: str):
        with self.lock:
            self.normal_errors.append(what)

    def outcome(self, case: str, status):
        with self.lock:
            key = f"{case}: {status}"
            self.hostile[key] = self.hostile.get(key, 0) + 1

    def anomaly(self, what: str):
        with self.lock:
            self.hostile_errors.append(what)


def normal_client(url: str, seed: int, stop: threading.Event, tally: Tally) -> None:
    """Batches of 1 to 20,000 rows through one client, each answer checked: the Lambert
    in closed form, the GGX against the model built here from the same spec."""
    rng = np.random.default_rng(seed)
    gold = models.from_spec(SPECS["gold"])
    with Client(url, timeout=WAIT_S) as c:
        while not stop.is_set():
            n = int(rng.choice([1, 17, 1000, 20_000]))
            wi = rng.normal(size=(n, 3)).astype("<f4")
            wo = rng.normal(size=(n, 3)).astype("<f4")
            wo[:, 2] = np.abs(wo[:, 2])  # wi below the horizon about half the time
            try:
                f = c.eval("white", wi, wo)
                lit = (wi[:, 2] > 0) & (wo[:, 2] > 0)
                want = np.where(lit, ALBEDO / np.pi, 0.0)[:, None].repeat(3, axis=1)
                np.testing.assert_allclose(f, want, rtol=RTOL, atol=0)
                p = c.pdf("white", wi, wo)
                cos_i = wi[:, 2].astype(np.float64) / np.linalg.norm(wi.astype(np.float64), axis=1)
                np.testing.assert_allclose(p, np.where(lit, cos_i / np.pi, 0.0), rtol=2.0**-20, atol=1e-7)
                g = c.eval("gold", wi, wo)
                np.testing.assert_allclose(g, gold.eval(wi, wo), rtol=RTOL, atol=1e-30)
                tally.ok()
            except Exception as e:  # every kind: the count of errors must be 0
                tally.error(f"{type(e).__name__}: {str(e)[:300]}")


def _answer(port: int, data: bytes, case: str, tally: Tally) -> None:
    """Send ``data`` on a new connection and tally its answer: a 5xx other than 503 with
    Retry-After is an anomaly (which answer each case should get is the hostile-client
    suite's to check, :mod:`test_hostile_clients`)."""
    with Conn(port, WAIT_S) as c:
        c.send(data)
        try:
            r = c.response()
        except Closed:
            tally.outcome(case, "closed")
            return
        tally.outcome(case, r.status)
        if r.status >= 500 and not (r.status == 503 and r.header("retry-after")):
            tally.anomaly(f"{case}: {r!r}")


def _idle(port, tally, rng, stop):
    conns = [Conn(port, WAIT_S) for _ in range(20)]
    stop.wait(0.5)
    for c in conns:
        c.close()
    tally.outcome("idle", "done")


def _trickle(port, tally, rng, stop):
    """Three seconds of a body at a few bytes a second, then the client goes away."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Content-Length", "2400")]))
        for _ in range(10):
            if stop.wait(0.3) or not c.send(b"\0"):
                break
    tally.outcome("trickle", "done")


def _stall(port, tally, rng, stop):
    """A body stopped half way: the server closes the connection."""
    with Conn(port, WAIT_S) as c:
        c.send(query("white", "pdf", b"", headers=[("Content-Length", "2400")]) + b"\0" * 1000)
        out = []
        try:
            while True:
                out.append(c.response())
        except Closed:
            pass
        except TimeoutError:
            tally.anomaly(f"stall: the connection was not closed {WAIT_S} s after {out}; unread {c.unread()[:200]!r}")
            return
        tally.outcome("stall", ",".join(str(r.status) for r in out) or "closed")


def _oversized(port, tally, rng, stop):
    case = int(rng.integers(3))
    if case == 0:  # a declared batch over the limit, no body
        _answer(port, query("white", "eval", b"", headers=[("Content-Length", str((MAX_BATCH + 1) * 24))]),
                "oversized batch", tally)
    elif case == 1:  # a tiny JSON sample asking for a billion rows
        _answer(port, json_query("white", "sample", {"wo": [[0, 0, 1]], "seed": 3, "count": 10**9}),
                "huge count", tally)
    else:  # a head over 64 KiB
        _answer(port, request("GET", "/healthz", headers=[("X-Junk", "a" * (100 << 10))]), "huge head", tally)


_BAD_UPLOADS = [("bad.exr", b"\x76\x2f\x31\x02" + b"\0" * 200), ("window.exr", exr_file(1 << 30, 1 << 30, ["Y"])),
                ("loop.onnx", onnx_loop()), ("cut.binary", b"\x5a\0\0\0\x5a\0\0\0\xb4\0\0\0" + b"\0" * 800)]


def _malformed_upload(port, tally, rng, stop):
    filename, data = _BAD_UPLOADS[int(rng.integers(len(_BAD_UPLOADS)))]
    _answer(port, upload(TOKEN, f"bad-{rng.integers(1 << 30)}", filename, data), f"upload {filename}", tally)


def _pipeline(port, tally, rng, stop):
    """200 queries sent at once on a connection that reads none of the answers."""
    one = query("white", "eval", rows_bytes([0, 0, 1], [0, 0, 1]))
    with Conn(port, 5, rcvbuf=4096) as c:
        try:
            c.send(one * 200)
        except TimeoutError:
            pass
        stop.wait(0.5)
    tally.outcome("pipeline", "done")


HOSTILE = [_idle, _trickle, _stall, _oversized, _malformed_upload, _pipeline]


def hostile_client(port: int, seed: int, stop: threading.Event, tally: Tally) -> None:
    rng = np.random.default_rng(seed)
    while not stop.is_set():
        case = HOSTILE[int(rng.integers(len(HOSTILE)))]
        try:
            case(port, tally, rng, stop)
        except Exception as e:
            tally.anomaly(f"{case.__name__}: {type(e).__name__}: {e}")


def run_mix(server, seconds: float, tally: Tally) -> None:
    """Two normal and three hostile clients for ``seconds``."""
    port = int(server.url.rsplit(":", 1)[1])
    stop = threading.Event()
    threads = [threading.Thread(target=normal_client, args=(server.url, k, stop, tally)) for k in range(2)]
    threads += [threading.Thread(target=hostile_client, args=(port, 100 + k, stop, tally)) for k in range(3)]
    for t in threads:
        t.start()
    stop.wait(seconds)
    stop.set()
    for t in threads:
        t.join(WAIT_S * 2)
        assert not t.is_alive(), f"a client thread still runs {WAIT_S * 2} s after the end"


def test_soak_normal_clients_see_no_error_and_memory_stays_flat(server):
    workers = server.worker_pids()
    assert len(workers) == 2, workers
    warm = Tally()
    run_mix(server, WARMUP_S, warm)
    assert not warm.normal_errors, warm.normal_errors[:5]
    start = {p: rss_bytes(p) for p in workers}
    soak = Tally()
    run_mix(server, SOAK_S, soak)
    end = {p: rss_bytes(p) for p in workers}
    summary = (f"{soak.normal_ok} normal rounds, hostile {soak.hostile}; RSS MiB after warm-up "
               f"{[start[p] >> 20 for p in workers]}, at the end {[end[p] >> 20 for p in workers]}")
    print(summary)  # shown with -s, and on failure
    assert not soak.normal_errors, f"{len(soak.normal_errors)} errors, e.g. {soak.normal_errors[:3]}; {summary}"
    assert soak.normal_ok > 0, summary
    assert not soak.hostile_errors, f"{soak.hostile_errors[:5]}; {summary}"
    assert server.worker_pids() == workers, f"a worker was replaced; {summary}"
    for p in workers:
        assert end[p] <= start[p] * (1 + RSS_GROWTH), summary

"""Section ``service``: the HTTP service over loopback against the same work in-process.

Every server is a real ``brdf serve`` subprocess on 127.0.0.1 (started and stopped here).

* binary eval of 65,536-pair batches through :class:`brdf_client.Client` against
  ``brdf.eval`` in this process on the same batches, one request at a time and with the
  client's requests in flight (target: >= 0.5 of in-process and >= 5 M queries/s);
* single-pair latency, JSON and binary (target: JSON p50 <= 1 ms), and the JSON / binary
  cost ratio at several batch sizes;
* requests per second with 2 workers and several client processes (target: >= 3000/s);
* a bounded load test: several client processes, mixed eval / sample batches, for 60 s
  (``--quick``: 10 s), counting errors and sampling the server's resident memory;
* start-up with a 3-material scene on a 100-material catalog against a catalog of just
  those 3 (target: time and memory within 2x).

``python -m bench.service [--quick]`` runs this section alone.
"""

from __future__ import annotations

import http.client
import json
import multiprocessing as mp
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from . import Context, section
from .report import table

BATCH = 65536
#: batches per throughput measurement
BATCHES = 8
OCTET = "application/octet-stream"
#: materials measured for throughput: (id, spec)
MATERIALS = [
    ("white-lambert", {"model": "lambert", "albedo": 0.8}),
    ("gold", {"model": "microfacet", "distribution": "ggx", "alpha": 0.15, "ior": "Au"}),
    ("chrome-table", {"model": "table", "source": {"model": "nbrdf", "material": "chrome"}}),
]
SCENE_IDS = ["white-lambert", "gold", "chrome-table"]


def _hemisphere(rng, n):
    z = rng.random(n)
    phi = 2 * np.pi * rng.random(n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _write_catalog(folder: Path, entries, name="catalog.json") -> Path:
    path = folder / name
    path.write_text(json.dumps([{"id": i, "spec": s, "description": ""} for i, s in entries]))
    return path


def _rss_bytes(pid: int) -> int:
    """Resident memory of a process and its children (the workers), from /proc."""
    total = 0
    pids = [pid]
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        pids += [int(c) for c in children]
    except OSError:
        pass
    for p in pids:
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
        except OSError:
            pass
    return total


def _median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _interleaved(ways: dict, repeats: int) -> dict:
    """Median seconds of each callable, timed in turn within every round (after one
    warm-up round)."""
    times = {k: [] for k in ways}
    for r in range(repeats + 1):
        for k, fn in ways.items():
            t0 = time.perf_counter()
            fn()
            if r:
                times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


# -- load generation in client processes ----------------------------------------------------
def _client_process(port: int, mix: str, seconds: float, seed: int, out) -> None:
    """Send requests for ``seconds`` on one kept-alive connection; report counts and latencies.

    ``mix``: "single" (1-pair binary eval) or "mixed" (eval and sample, 1..4096 rows).
    """
    rng = np.random.default_rng(seed)
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    headers = {"Content-Type": "application/octet-stream"}
    bodies = []
    for n in ([1] if mix == "single" else [1, 16, 256, 4096]):
        wi, wo = _hemisphere(rng, n), _hemisphere(rng, n)
        pair = np.concatenate([wi, wo], axis=1).astype("<f4").tobytes()
        samp = np.concatenate([wo, rng.random((n, 3))], axis=1).astype("<f4").tobytes()
        bodies.append(("eval", n, pair))
        if mix == "mixed":
            bodies.append(("sample", n, samp))
    ok = errors = rows = 0
    latencies = []
    deadline = time.perf_counter() + seconds
    i = 0
    while time.perf_counter() < deadline:
        op, n, body = bodies[i % len(bodies)] if mix == "single" else bodies[rng.integers(len(bodies))]
        i += 1
        material = "white-lambert" if mix == "single" else ("gold", "chrome-table")[i % 2]
        t0 = time.perf_counter()
        try:
            conn.request("POST", f"/v1/materials/{material}/{op}", body=body, headers=headers)
            r = conn.getresponse()
            data = r.read()
            good = r.status == 200 and int(r.headers.get("X-Count", -1)) == n and len(data) > 0
        except (OSError, http.client.HTTPException):
            good = False
            conn.close()
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        latencies.append(time.perf_counter() - t0)
        ok += good
        errors += not good
        rows += n if good else 0
    conn.close()
    out.put({"ok": ok, "errors": errors, "rows": rows, "latencies": latencies})


def _run_clients(port: int, processes: int, mix: str, seconds: float, on_tick=None) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_client_process, args=(port, mix, seconds, 100 + k, queue)) for k in range(processes)]
    for p in procs:
        p.start()
    t0 = time.perf_counter()
    results = []
    try:
        while len(results) < processes and time.perf_counter() - t0 < seconds + 120:
            if on_tick is not None:
                on_tick()
            try:
                results.append(queue.get(timeout=1.0))
            except Exception:  # queue.Empty: keep ticking
                pass
    finally:
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
    wall = time.perf_counter() - t0
    lat = np.concatenate([r["latencies"] for r in results]) if results else np.zeros(1)
    return {"ok": sum(r["ok"] for r in results), "errors": sum(r["errors"] for r in results)
            + (processes - len(results)), "rows": sum(r["rows"] for r in results), "seconds": seconds,
            "wall": wall, "p50": float(np.median(lat)), "p99": float(np.quantile(lat, 0.99))}


# -- the measurements ----------------------------------------------------------------------------
def _throughput(urls: dict[int, str], ctx: Context, rng) -> str:
    """Binary eval of 65,536-pair batches through one :class:`brdf_client.Client` per server.

    ``urls``: workers -> URL of a server started with that many workers. In-process
    baseline: the faster of ``brdf.eval`` on one batch at a time and on all the batches in
    one call, on the same (float32-exact) directions, with the server's allocator settings
    (:func:`brdf.service.tuning.keep_freed_memory`). Over loopback: one request at a time (a
    call per batch), and one call over all the batches, which the client splits into
    65,536-pair requests with ``Client.concurrency`` of them in flight.
    """
    from brdf import models
    from brdf_client import Client
    from brdf.service import tuning

    tuning.keep_freed_memory()  # as the server: no page faults on every new array
    n = BATCH * BATCHES
    wi, wo = _hemisphere(rng, n), _hemisphere(rng, n)
    wi32, wo32 = wi.astype(np.float32).astype(np.float64), wo.astype(np.float32).astype(np.float64)
    batches = [slice(k * BATCH, (k + 1) * BATCH) for k in range(BATCHES)]
    one, most = min(urls), max(urls)
    clients = {w: Client(u, chunk_rows=BATCH) for w, u in urls.items()}
    in_flight = clients[most].concurrency
    rows = []
    try:
        for mid, spec in MATERIALS:
            brdf = models.from_spec(spec)
            ways = {"per batch": lambda: [brdf.eval(wi32[s], wo32[s]) for s in batches],
                    "one call": lambda: brdf.eval(wi32, wo32),
                    "serial": lambda: [clients[one].eval(mid, wi[s], wo[s]) for s in batches]}
            ways.update({w: (lambda c=c: c.eval(mid, wi, wo)) for w, c in clients.items()})
            t = _interleaved(ways, max(ctx.repeats, 5))  # in turn, round after round
            local = min(t["per batch"], t["one call"])
            row = [mid, n / local / 1e6, n / t["serial"] / 1e6, local / t["serial"]]
            for w in sorted(urls):
                row += [n / t[w] / 1e6, local / t[w]]
            rows.append(row + ["met" if local / t[most] >= 0.5 and n / t[most] >= 5e6 else "missed"])
    finally:
        for c in clients.values():
            c.close()
    head = ["material", "in-process M/s", f"{one} worker, one at a time M/s", "ratio"]
    for w in sorted(urls):
        head += [f"{w} worker{'s' if w > 1 else ''}, {in_flight} in flight M/s", "ratio"]
    return table(head + [f"target ({most} workers, {in_flight} in flight: >=0.5, >=5 M/s)"], rows) + (
        f"\n\n{BATCHES} batches of {BATCH:,} pairs per measurement, all ways measured in turn round after "
        f"round. In-process: the faster of one `brdf.eval` per batch and one over all {n:,} pairs, with the "
        f"server's allocator settings (`service.tuning.keep_freed_memory`; without them Lambert's in-process "
        f"rate is up to 1.5x lower). One at a time: a `Client.eval` call per batch, each waiting for its "
        f"answer. In flight: one `Client.eval` over all the pairs, which the client sends as {BATCHES} "
        f"requests of {BATCH:,} pairs, {in_flight} at a time on their own connections (its default "
        f"`concurrency`), so that packing, transport and the server's work overlap; with {most} workers "
        f"(one per core here) the requests are answered by separate processes.")


def _latency(url: str, ctx: Context, rng) -> str:
    import httpx
    from brdf_client import Client

    n = 300 if ctx.quick else 2000
    one = {"wi": [[0.3, 0.1, 0.9]], "wo": [[-0.2, 0.4, 0.8]]}
    one_json = json.dumps(one).encode()
    one_bin = np.array([[0.3, 0.1, 0.9, -0.2, 0.4, 0.8]], "<f4").tobytes()
    octet = {"Content-Type": "application/octet-stream"}
    path = "/v1/materials/white-lambert/eval"
    host, port = url.rsplit("/", 1)[-1].rsplit(":", 1)
    conn = http.client.HTTPConnection(host, int(port))

    def raw(body, media):
        conn.request("POST", path, body=body, headers={"Content-Type": media})
        r = conn.getresponse()
        r.read()
        if r.status != 200:
            raise RuntimeError(f"{path}: {r.status}")

    out = []
    with httpx.Client(base_url=url) as h, Client(url) as client:
        wi1, wo1 = np.array(one["wi"]), np.array(one["wo"])
        for label, call in (
            ("JSON, 1 pair, http.client", lambda: raw(one_json, "application/json")),
            ("binary, 1 pair, http.client", lambda: raw(one_bin, OCTET)),
            ("binary, 1 pair, brdf_client", lambda: client.eval("white-lambert", wi1, wo1)),
            ("JSON, 1 pair, httpx", lambda: h.post(path, json=one).raise_for_status()),
            ("binary, 1 pair, httpx", lambda: h.post(path, content=one_bin, headers=octet).raise_for_status()),
        ):
            for _ in range(50):
                call()
            lat = []
            for _ in range(n):
                t0 = time.perf_counter()
                call()
                lat.append(time.perf_counter() - t0)
            out.append([label, np.median(lat) * 1e3, np.quantile(lat, 0.99) * 1e3])
        cost = []
        for size in (1, 256, 4096) if ctx.quick else (1, 256, 4096, 65536):
            wi, wo = _hemisphere(rng, size), _hemisphere(rng, size)
            body = {"wi": wi.tolist(), "wo": wo.tolist()}
            raw = np.concatenate([wi, wo], axis=1).astype("<f4").tobytes()
            reps = max(3, ctx.repeats)
            tj = _median_time(lambda: h.post("/v1/materials/gold/eval", json=body).raise_for_status(), reps)
            tb = _median_time(lambda: h.post("/v1/materials/gold/eval", content=raw, headers=octet).raise_for_status(), reps)
            cost.append([size, tj * 1e3, tb * 1e3, tj / tb])
    conn.close()
    p50, p50_httpx = out[0][1], out[3][1]
    text = table(["request (one kept-alive connection)", "p50 ms", "p99 ms"], out)
    text += (f"\n\nJSON single-pair p50 {p50:.2f} ms with `http.client`: target <= 1 ms "
             f"{'met' if p50 <= 1 else 'missed'}. Through httpx the same request takes {p50_httpx:.2f} ms: "
             f"the difference is httpx's own per-request work in the client process (which is why "
             f"`brdf_client` sends its queries over its own HTTP/1.1 transport, `brdf_client._lean`).\n\n")
    text += table(["pairs", "JSON ms", "binary ms", "JSON / binary"], cost)
    return text


def _requests_per_second(catalog: Path, ctx: Context) -> str:
    from brdf.service.testing import running_server

    seconds = 3.0 if ctx.quick else 10.0
    rows = []
    for workers, clients in ((1, 4), (2, 4), (2, 8)):
        with running_server(["--no-builtin", "--catalog", str(catalog), "--workers", str(workers)],
                            timeout=180) as server:
            port = int(server.url.rsplit(":", 1)[1])
            _run_clients(port, 2, "single", 1.0)  # warm every worker
            r = _run_clients(port, clients, "single", seconds)
            rate = r["ok"] / r["seconds"]
            rows.append([workers, clients, rate, r["p50"] * 1e3, r["p99"] * 1e3, r["errors"],
                         ("met" if rate >= 3000 else "missed") if workers == 2 else ""])
    return table(["workers", "client processes", "requests/s", "p50 ms", "p99 ms", "errors",
                  "target >= 3000/s (2 workers)"], rows) + \
        "\n\nSingle-pair binary eval on kept-alive connections (`http.client`); clients and server share the machine's cores."


def _load_test(catalog: Path, ctx: Context) -> str:
    from brdf.service.testing import running_server

    seconds = 10.0 if ctx.quick else 60.0
    scene = catalog.parent / "scene.json"
    scene.write_text(json.dumps({"materials": SCENE_IDS, "needs": ["eval", "sample"]}))
    with running_server(["--no-builtin", "--catalog", str(catalog), "--scene", str(scene), "--workers", "2"],
                        timeout=300, ready_path="/readyz") as server:
        port = int(server.url.rsplit(":", 1)[1])
        _run_clients(port, 3, "mixed", 3.0 if ctx.quick else 10.0)  # warm-up: pools reach working size
        samples = []
        r = _run_clients(port, 3, "mixed", seconds, on_tick=lambda: samples.append(_rss_bytes(server.pid)))
        samples.append(_rss_bytes(server.pid))
    mib = np.array(samples, dtype=np.float64) / 2**20
    third = max(1, len(mib) // 3)
    first, last = float(np.median(mib[:third])), float(np.median(mib[-third:]))
    growth = (last - first) / first if first else 0.0
    flat = abs(growth) <= 0.05
    return (table(["seconds", "client processes", "requests", "rows", "errors", "p50 ms", "p99 ms",
                   "RSS first third MiB", "RSS last third MiB", "RSS max MiB"],
                  [[seconds, 3, r["ok"], r["rows"], r["errors"], r["p50"] * 1e3, r["p99"] * 1e3,
                    first, last, float(mib.max())]])
            + f"\n\nMixed binary eval / sample of 1-4096 rows on `gold` and `chrome-table`, 2 workers. "
              f"Errors: {r['errors']} ({'met' if r['errors'] == 0 else 'missed'}: zero); memory change "
              f"{growth * 100:+.1f} % between the first and last third ({'flat' if flat else 'NOT flat'}, "
              f"threshold 5 %).")


def _startup(folder: Path, ctx: Context) -> str:
    from brdf.service.testing import running_server

    few = _write_catalog(folder, MATERIALS, "three.json")
    many_entries = list(MATERIALS)
    rng = np.random.default_rng(ctx.seed)
    for k in range(100 - len(MATERIALS)):
        kind = k % 3
        if kind == 0:
            spec = {"model": "lambert", "albedo": float(rng.uniform(0.1, 0.9))}
        elif kind == 1:
            spec = {"model": "microfacet", "distribution": "ggx", "alpha": float(rng.uniform(0.05, 0.8)), "ior": "Cu"}
        else:
            spec = {"model": "table", "source": {"model": "nbrdf", "material": "nickel"}, "shape": [90, 90, 180 - k]}
        many_entries.append((f"m{k:03d}", spec))
    many = _write_catalog(folder, many_entries, "hundred.json")
    scene = folder / "scene3.json"
    scene.write_text(json.dumps({"materials": SCENE_IDS, "needs": ["eval", "sample", "pdf"]}))
    rows = []
    for label, cat in (("3 materials", few), ("100 materials", many)):
        t0 = time.perf_counter()
        with running_server(["--no-builtin", "--catalog", str(cat), "--scene", str(scene)], timeout=300,
                            ready_path="/readyz") as server:
            ready = time.perf_counter() - t0
            rows.append([label, ready, _rss_bytes(server.pid) / 2**20])
    t_ratio, m_ratio = rows[1][1] / rows[0][1], rows[1][2] / rows[0][2]
    return (table(["catalog", "start to ready s", "RSS MiB"], rows)
            + f"\n\nSame 3-material scene (eval, sample, pdf) on both; 100 / 3 ratios: time {t_ratio:.2f}x, "
              f"memory {m_ratio:.2f}x (target within 2x: {'met' if max(t_ratio, m_ratio) <= 2 else 'missed'}).")


@section("service", "HTTP service (loopback)")
def run(ctx: Context) -> str:
    from brdf.service.testing import running_server

    rng = np.random.default_rng(ctx.seed)
    parts = []
    with tempfile.TemporaryDirectory(prefix="brdf-bench-") as tmp:
        folder = Path(tmp)
        catalog = _write_catalog(folder, MATERIALS)
        scene = folder / "warm.json"
        scene.write_text(json.dumps({"materials": SCENE_IDS, "needs": ["eval", "sample"]}))
        serve = ["--no-builtin", "--catalog", str(catalog), "--scene", str(scene)]
        with running_server(serve, timeout=300, ready_path="/readyz") as server, \
                running_server(serve + ["--workers", "2"], timeout=300, ready_path="/readyz") as server2:
            parts += ["### Binary eval, 65,536-pair batches, one client",
                      _throughput({1: server.url, 2: server2.url}, ctx, rng)]
        with running_server(serve, timeout=300, ready_path="/readyz") as server:
            parts += ["### Latency and JSON against binary", _latency(server.url, ctx, rng)]
        parts += ["### Requests per second", _requests_per_second(catalog, ctx)]
        parts += ["### Load test", _load_test(catalog, ctx)]
        parts += ["### Start-up with a scene", _startup(folder, ctx)]
    parts.append(f"_{os.cpu_count()} cores shared by the server, its workers and the client processes._")
    return "\n\n".join(parts)


if __name__ == "__main__":
    import sys

    print(run(Context(quick="--quick" in sys.argv, repeats=2 if "--quick" in sys.argv else 5)))

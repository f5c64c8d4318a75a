"""Section ``service``: the HTTP service over loopback, this tree against the baseline
commit (:data:`BASELINE`), side by side in one run, and against the same work in-process.

Every server is a real ``serve`` subprocess on 127.0.0.1 (started and stopped here). The
baseline is extracted from git (``git archive``) into a folder of the system's temporary
directory, kept for later runs (with its compiled kernels' cache); its packages were
top-level (``models``, ``service``), so its server runs as ``python -m service.cli serve``
with that folder on ``PYTHONPATH``, and it is measured with its own client
(``clients/python``) and its own models in a process of their own
(:mod:`bench.service_probe`), so that the two clients never meet in one process. Both
versions run at the same time, each with 2 workers and the same catalog and scene, and are
measured in turn, round after round:

* binary eval of 65,536-pair batches through ``brdf_client.Client`` (2 requests in flight)
  against the same version's ``eval`` in-process on the same batches (target for GGX gold
  and the chrome table: >= 0.5 of in-process and >= 5 M queries/s; Lambert's stated);
* single-pair latency, JSON and binary, on one kept-alive connection (target: JSON p50
  <= 1 ms);
* requests per second: single-pair binary eval from 4 client processes (target: >= 3000/s).

Then, for this tree only: the JSON / binary cost at several batch sizes, a bounded load test
(several client processes, mixed eval / sample batches, for 60 s; ``--quick``: 10 s)
counting errors and sampling the server's resident memory, and start-up with a 3-material
scene on a 100-material catalog against a catalog of just those 3 (target: time and memory
within 2x).

``python -m bench.service [--quick]`` runs this section alone.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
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


# -- the two versions ------------------------------------------------------------------------
BASELINE = "be6c31d"
REPO = Path(__file__).resolve().parents[1]
PROBE = Path(__file__).resolve().parent / "service_probe.py"


@dataclass(frozen=True)
class Version:
    """A version of the service: how to start its server and measure it with its client."""

    label: str
    command: tuple[str, ...]    # the ``serve`` command
    models: str                 # the module of its models, for the probe
    pythonpath: str | None = None  # what goes first on PYTHONPATH (None: this tree, installed)
    cwd: str | None = None

    def env(self, *first: str) -> dict:
        parts = [*first, self.pythonpath] if self.pythonpath else list(first)
        rest = os.environ.get("PYTHONPATH")
        return {"PYTHONPATH": os.pathsep.join(parts + ([rest] if rest else []))} if parts else {}


CURRENT = Version("after", (sys.executable, "-m", "brdf.service.cli", "serve"), "brdf.models")


def _baseline() -> tuple[Version | None, str]:
    """The baseline commit, extracted once into a folder of the system's temporary directory
    and kept there (its compiled kernels are cached beside its sources, so later runs skip
    compiling them); None and the reason where it cannot be extracted."""
    folder = Path(tempfile.gettempdir()) / f"brdf-bench-baseline-{BASELINE}"
    done = folder / ".extracted"
    if not done.exists():
        try:
            archive = subprocess.run(["git", "-C", str(REPO), "archive", BASELINE], capture_output=True,
                                     timeout=120, check=True).stdout
            folder.mkdir(parents=True, exist_ok=True)
            subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, capture_output=True, timeout=120,
                           check=True)
        except (OSError, subprocess.SubprocessError) as e:
            return None, f"baseline {BASELINE} not measured: cannot extract it from git ({e})"
        done.touch()
    return Version(f"before ({BASELINE})", (sys.executable, "-m", "service.cli", "serve"), "models",
                   str(folder), str(folder)), ""


class _Probe:
    """A :mod:`bench.service_probe` process measuring one version through its own client."""

    def __init__(self, version: Version, url: str, seed: int, n: int):
        env = {**os.environ, **version.env(*([str(Path(version.pythonpath) / "clients" / "python")]
                                             if version.pythonpath else []))}
        self.proc = subprocess.Popen([sys.executable, "-P", str(PROBE), version.models, url, str(seed), str(n)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
                                     cwd=version.cwd)

    def measure(self, material: str, spec: dict, batch: int) -> dict:
        self.proc.stdin.write(json.dumps({"material": material, "spec": spec, "batch": batch}) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"service probe exited with status {self.proc.wait()}")
        return json.loads(line)

    def close(self) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()


# -- the measurements ----------------------------------------------------------------------------
def _throughput(urls: dict[Version, str], ctx: Context) -> str:
    """Binary eval of 65,536-pair batches, every version in turn, round after round."""
    n = BATCH * (2 if ctx.quick else BATCHES)
    rounds = 2 if ctx.quick else max(ctx.repeats, 5)
    probes = {v: _Probe(v, u, ctx.seed, n) for v, u in urls.items()}
    rows = []
    try:
        for mid, spec in MATERIALS:
            best = {v: {"local_s": np.inf, "service_s": np.inf} for v in probes}
            for r in range(rounds + 1):  # the first round warms up
                for v, probe in probes.items():
                    got = probe.measure(mid, spec, BATCH)
                    if r:
                        best[v] = {k: min(best[v][k], got[k]) for k in got}
            for v in probes:
                local, service = n / best[v]["local_s"] / 1e6, n / best[v]["service_s"] / 1e6
                target = ("met" if service / local >= 0.5 and service >= 5 else "missed") if mid != "white-lambert" \
                    else "(stated)"
                rows.append([mid, v.label, local, service, service / local, target])
    finally:
        for probe in probes.values():
            probe.close()
    return table(["material", "version", "in-process M/s", "service M/s (2 workers, 2 in flight)", "ratio",
                  "target >= 0.5 and >= 5 M/s"], rows) + (
        f"\n\nBest of {rounds} rounds of {n:,} pairs, every version measured in turn within each round. "
        f"In-process: the faster of one `eval` per {BATCH:,}-pair batch and one over all the pairs, with the "
        f"version's own models in the probe process, with the server's allocator settings. Service: one "
        f"`brdf_client.Client.eval` over all the pairs (the version's own client), which sends them as "
        f"{BATCH:,}-pair requests, 2 at a time on their own connections, to a server of 2 workers. Which "
        f"worker takes each connection is the kernel's choice, so a round may find both on one worker.")


def _latency(urls: dict[Version, str], ctx: Context) -> str:
    """Single-pair requests on one kept-alive connection per version, in turn."""
    n = 300 if ctx.quick else 2000
    one_json = json.dumps({"wi": [[0.3, 0.1, 0.9]], "wo": [[-0.2, 0.4, 0.8]]}).encode()
    one_bin = np.array([[0.3, 0.1, 0.9, -0.2, 0.4, 0.8]], "<f4").tobytes()
    path = "/v1/materials/white-lambert/eval"
    kinds = (("JSON", one_json, "application/json"), ("binary", one_bin, OCTET))
    conns = {v: http.client.HTTPConnection("127.0.0.1", int(u.rsplit(":", 1)[1])) for v, u in urls.items()}
    lat = {(v, k): [] for v in urls for k, _, _ in kinds}
    try:
        for r in range(n + 50):  # the first 50 warm up
            for v, conn in conns.items():
                for kind, body, media in kinds:
                    t0 = time.perf_counter()
                    conn.request("POST", path, body=body, headers={"Content-Type": media})
                    resp = conn.getresponse()
                    resp.read()
                    if resp.status != 200:
                        raise RuntimeError(f"{v.label} {path}: {resp.status}")
                    if r >= 50:
                        lat[v, kind].append(time.perf_counter() - t0)
    finally:
        for conn in conns.values():
            conn.close()
    rows = []
    for (v, kind), t in lat.items():
        p50 = float(np.median(t)) * 1e3
        rows.append([v.label, kind, p50, float(np.quantile(t, 0.99)) * 1e3,
                     ("met" if p50 <= 1 else "missed") if kind == "JSON" else ""])
    return table(["version", "single pair", "p50 ms", "p99 ms", "target JSON p50 <= 1 ms"], rows) + (
        f"\n\n{n} requests of each kind per version on one kept-alive `http.client` connection, the versions "
        f"and kinds in turn.")


def _json_binary_cost(url: str, ctx: Context, rng) -> str:
    host, port = url.rsplit("/", 1)[-1].rsplit(":", 1)
    conn = http.client.HTTPConnection(host, int(port))

    def post(body, media):
        conn.request("POST", "/v1/materials/gold/eval", body=body, headers={"Content-Type": media})
        r = conn.getresponse()
        r.read()
        if r.status != 200:
            raise RuntimeError(f"gold eval: {r.status}")

    cost = []
    try:
        for size in (1, 256, 4096) if ctx.quick else (1, 256, 4096, 65536):
            wi, wo = _hemisphere(rng, size), _hemisphere(rng, size)
            js = json.dumps({"wi": wi.tolist(), "wo": wo.tolist()}).encode()
            raw = np.concatenate([wi, wo], axis=1).astype("<f4").tobytes()
            t = _interleaved({"json": lambda: post(js, "application/json"), "binary": lambda: post(raw, OCTET)},
                             max(3, ctx.repeats))
            cost.append([size, t["json"] * 1e3, t["binary"] * 1e3, t["json"] / t["binary"]])
    finally:
        conn.close()
    return table(["pairs", "JSON ms", "binary ms", "JSON / binary"], cost) + \
        "\n\nGGX gold eval on one kept-alive `http.client` connection, median of the rounds."


def _requests_per_second(urls: dict[Version, str], ctx: Context) -> str:
    seconds = 2.0 if ctx.quick else 10.0
    rounds = 1 if ctx.quick else 2
    clients = 4
    got = {v: [] for v in urls}
    for v, u in urls.items():  # warm every worker
        _run_clients(int(u.rsplit(":", 1)[1]), 2, "single", 1.0)
    for _ in range(rounds):
        for v, u in urls.items():
            got[v].append(_run_clients(int(u.rsplit(":", 1)[1]), clients, "single", seconds))
    rows = []
    for v, runs in got.items():
        r = max(runs, key=lambda x: x["ok"])
        rate = r["ok"] / r["seconds"]
        rows.append([v.label, clients, rate, r["p50"] * 1e3, r["p99"] * 1e3, sum(x["errors"] for x in runs),
                     "met" if rate >= 3000 else "missed"])
    return table(["version", "client processes", "requests/s", "p50 ms", "p99 ms", "errors",
                  "target >= 3000/s"], rows) + (
        f"\n\nSingle-pair binary eval on kept-alive `http.client` connections, 2 workers, best of {rounds} "
        f"run(s) of {seconds:g} s per version, the versions in turn; clients and servers share the machine's cores.")


def _load_test(server, ctx: Context) -> str:
    """Mixed load on a started server (2 workers, the warm scene), sampling its memory."""
    seconds = 10.0 if ctx.quick else 60.0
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
        with running_server(["--no-builtin", "--catalog", str(cat), "--scene", str(scene)], timeout=900,
                            ready_path="/readyz") as server:
            ready = time.perf_counter() - t0
            rows.append([label, ready, _rss_bytes(server.pid) / 2**20])
    t_ratio, m_ratio = rows[1][1] / rows[0][1], rows[1][2] / rows[0][2]
    return (table(["catalog", "start to ready s", "RSS MiB"], rows)
            + f"\n\nSame 3-material scene (eval, sample, pdf) on both; 100 / 3 ratios: time {t_ratio:.2f}x, "
              f"memory {m_ratio:.2f}x (target within 2x: {'met' if max(t_ratio, m_ratio) <= 2 else 'missed'}).")


def _part(title: str, measure) -> list[str]:
    """A measured part of the report under its heading, also printed to stderr as soon as it
    is done; a part that fails says why in its place, and the others are still measured."""
    try:
        text = measure()
    except Exception as e:  # noqa: BLE001 - reported in the section, not fatal to it
        text = f"_not measured: {type(e).__name__}: {str(e)[:500]}_"
    print(f"### {title}\n\n{text}\n", file=sys.stderr, flush=True)
    return [f"### {title}", text]


@section("service", "HTTP service (loopback)")
def run(ctx: Context) -> str:
    from brdf.service.testing import running_server

    rng = np.random.default_rng(ctx.seed)
    parts = []
    with tempfile.TemporaryDirectory(prefix="brdf-bench-") as tmp:
        folder = Path(tmp)
        baseline, why = _baseline()
        versions = [v for v in (baseline, CURRENT) if v is not None]
        catalog = _write_catalog(folder, MATERIALS)
        scene = folder / "warm.json"
        scene.write_text(json.dumps({"materials": SCENE_IDS, "needs": ["eval", "sample"]}))
        serve = ["--no-builtin", "--catalog", str(catalog), "--scene", str(scene), "--workers", "2"]
        with contextlib.ExitStack() as stack:
            servers = {}
            for v in versions:
                try:
                    servers[v] = stack.enter_context(running_server(serve, env=v.env(), command=v.command,
                                                                    cwd=v.cwd, timeout=900, ready_path="/readyz"))
                except RuntimeError as e:
                    if v is CURRENT:
                        raise
                    why = f"baseline {BASELINE} not measured: its server did not start ({str(e)[:300]})"
            urls = {v: s.url for v, s in servers.items()}
            if why:
                parts.append(f"_{why}._")
            parts += _part("Binary eval, 65,536-pair batches, before and after", lambda: _throughput(urls, ctx))
            parts += _part("Single-pair latency, before and after", lambda: _latency(urls, ctx))
            parts += _part("Requests per second, before and after", lambda: _requests_per_second(urls, ctx))
            parts += _part("JSON against binary", lambda: _json_binary_cost(urls[CURRENT], ctx, rng))
            parts += _part("Load test", lambda: _load_test(servers[CURRENT], ctx))
        parts += _part("Start-up with a scene", lambda: _startup(folder, ctx))
    parts.append(f"_{os.cpu_count()} cores shared by the servers, their workers and the client processes._")
    return "\n\n".join(parts)


if __name__ == "__main__":
    print(run(Context(quick="--quick" in sys.argv, repeats=2 if "--quick" in sys.argv else 5)))

"""Fault tests on a real server with 2 worker processes (``brdf serve --workers 2``).

* Coherence: a material created (Lambert albedo 0.2), queried until both workers hold it
  built, deleted and re-created under the same id (albedo 0.8) answers 0.8 / pi from every
  worker, on every connection.
* Durability: while a client thread creates (JSON specs and EXR uploads) and deletes
  materials, worker processes are killed with SIGKILL in a loop, one and then both at once
  (so that whichever is answering the client dies mid-request); granian replaces each. After
  a restart of the server on the same ``BRDF_DATA_DIR``, every material whose creation was
  answered 201 (and not deleted) answers its closed form, every deleted one is 404, no record
  is partial and no file is left that no record names.

Nothing here depends on timing: each wait is for a condition (bounded), kills land wherever
the client happens to be, and the invariants must hold for any interleaving (the step by
step kills of a writer are in ``test_service_store.py``).
"""

from __future__ import annotations

import contextlib
import http.client
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from brdf.service.app import READY_LOG
from brdf.service.catalog import SharedStore
from brdf.service.testing import free_port, wait_healthy

pytestmark = pytest.mark.timeout(600)
TOKEN = "s3cret"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
EVAL_ROUTE = (("method", "POST"), ("route", "/v1/materials/{material_id}/eval"), ("status", "200"))
#: connections opened one after the other until both workers have answered (a bound, not a wait)
MAX_CONNECTIONS = 300
START_S = 240


# -- a server whose log the test reads ---------------------------------------------------------
class Server:
    """``brdf serve --workers 2`` on a free port, its output in ``log``."""

    def __init__(self, tmp_path: Path, name: str, env: dict):
        self.port = free_port()
        self.log = tmp_path / f"{name}.log"
        catalog = tmp_path / "catalog.json"
        catalog.write_text(json.dumps([{"id": "src", "spec": {"model": "lambert", "albedo": 0.5}}]))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "brdf.service.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port),
             "--no-builtin", "--catalog", str(catalog), "--workers", "2"],
            env={**os.environ, **env}, stdin=subprocess.DEVNULL, stdout=self.log.open("wb"), stderr=subprocess.STDOUT)

    def ready_pids(self) -> list[int]:
        """Processes that logged :data:`READY_LOG`, in order, still running."""
        pids = [int(p) for p in re.findall(rf"{READY_LOG} (\d+)".encode(), self.log.read_bytes())]
        return [p for p in dict.fromkeys(pids) if _alive(p)]

    def wait(self, condition, what: str, timeout: float = START_S):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            got = condition()
            if got:
                return got
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"{what}: not within {timeout} s; log: {self.log.read_text(errors='replace')[-3000:]}")

    def start(self) -> "Server":
        wait_healthy(f"http://127.0.0.1:{self.port}", START_S, self.proc)
        self.wait(lambda: len(self.ready_pids()) >= 2, "2 workers ready")
        return self

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=30)


#: seconds after granian starts a worker in which that worker's death stops the whole server
#: (its crash loop detection, 5.5 s in granian 2.8), with a margin
CRASH_LOOP_S = 7.0


def _age(pid: int) -> float:
    """Seconds since process ``pid`` started (0 for one that is gone)."""
    try:
        start_ticks = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
    except (OSError, IndexError, ValueError):
        return 0.0
    return uptime - start_ticks / os.sysconf("SC_CLK_TCK")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@contextlib.contextmanager
def serving(tmp_path, name, env):
    server = Server(tmp_path, name, env)
    try:
        yield server.start()
    finally:
        server.stop()


def request(port: int, method: str, path: str, body: bytes | None = None, headers=None) -> tuple[int, bytes]:
    """One request on a new connection (the kernel hands it to either worker)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def f_normal(port: int, material_id: str) -> tuple[int, float | None]:
    status, body = request(port, "POST", f"/v1/materials/{material_id}/eval",
                           json.dumps({"wi": [[0, 0, 1]], "wo": [[0, 0, 1]]}).encode(),
                           {"Content-Type": "application/json"})
    return status, (float(np.mean(json.loads(body)["value"][0])) if status == 200 else None)


def create_json(port: int, material_id: str, albedo: float) -> int:
    body = json.dumps({"id": material_id, "spec": {"model": "lambert", "albedo": albedo}}).encode()
    return request(port, "POST", "/v1/materials", body, {**AUTH, "Content-Type": "application/json"})[0]


def create_upload(port: int, material_id: str, data: bytes) -> int:
    boundary = uuid.uuid4().hex
    body = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"id\"\r\n\r\n{material_id}\r\n"
            f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"t.exr\"\r\n"
            "Content-Type: application/octet-stream\r\n\r\n").encode() + data + f"\r\n--{boundary}--\r\n".encode()
    return request(port, "POST", "/v1/materials", body,
                   {**AUTH, "Content-Type": f"multipart/form-data; boundary={boundary}"})[0]


def evals_by_worker(folder: Path) -> dict[int, float]:
    """Eval requests answered by each worker process, from its own metrics file."""
    from prometheus_client.multiprocess import MultiProcessCollector

    out = {}
    for path in folder.glob("counter_*.db"):
        pid = int(path.stem.split("_")[1])
        for metric in MultiProcessCollector.merge([str(path)], accumulate=False):
            for s in metric.samples:
                if s.name == "brdf_http_requests_total" and tuple(sorted(s.labels.items())) == EVAL_ROUTE:
                    out[pid] = out.get(pid, 0) + s.value
    return out


# -- coherence ------------------------------------------------------------------------------------
def test_recreated_material_is_the_new_one_in_every_worker(tmp_path):
    metrics = tmp_path / "metrics"
    metrics.mkdir()
    env = {"BRDF_API_TOKEN": TOKEN, "BRDF_DATA_DIR": str(tmp_path / "data"), "PROMETHEUS_MULTIPROC_DIR": str(metrics)}
    with serving(tmp_path, "server", env) as server:
        port = server.port
        assert create_json(port, "x", 0.2) == 201
        sent = 0
        while len(evals_by_worker(metrics)) < 2 and sent < MAX_CONNECTIONS:
            sent += 1
            assert f_normal(port, "x") == (200, pytest.approx(0.2 / np.pi, rel=1e-6))
        before = evals_by_worker(metrics)
        assert len(before) == 2, f"{sent} connections all answered by one worker"  # both hold x built
        status, _ = request(port, "DELETE", "/v1/materials/x", headers=AUTH)
        assert status == 204
        assert create_json(port, "x", 0.8) == 201
        answers = []
        while not all(n > before.get(pid, 0) for pid, n in evals_by_worker(metrics).items()) or \
                len(answers) < 20:
            assert len(answers) < MAX_CONNECTIONS, "a worker answered no query after the re-create"
            answers.append(f_normal(port, "x"))
        assert answers == [(200, pytest.approx(0.8 / np.pi, rel=1e-6))] * len(answers)


# -- killed workers -----------------------------------------------------------------------------------
def albedo_of(i: int) -> float:
    """Material ``m<i>``: even i an upload of the EXR table of albedo 0.5, odd i a JSON spec."""
    return 0.5 if i % 2 == 0 else round(0.1 + 0.8 * ((i * 7919) % 97) / 97, 4)


class Client(threading.Thread):
    """Creates materials (JSON specs and EXR uploads, in turn) and deletes every third one,
    each request on a new connection, recording what the server answered."""

    def __init__(self, port: int, exr: bytes):
        super().__init__(daemon=True)
        self.port, self.exr = port, exr
        self.created: dict[str, float] = {}   # answered 201: id -> albedo
        self.deleted: set[str] = set()        # answered 204
        self.unknown: set[str] = set()        # no answer (the worker died): either outcome
        self.statuses: list[tuple[str, str, int]] = []  # (op, id, status) of unexpected answers
        self.ops = 0
        self.stop = threading.Event()

    def run(self) -> None:
        i = 0
        while not self.stop.is_set():
            material_id = f"m{i}"
            albedo = albedo_of(i)
            try:
                status = (create_upload(self.port, material_id, self.exr) if i % 2 == 0
                          else create_json(self.port, material_id, albedo))
            except (OSError, http.client.HTTPException):
                self.unknown.add(material_id)
            else:
                if status == 201:
                    self.created[material_id] = albedo
                else:
                    self.statuses.append(("create", material_id, status))
            if i % 3 == 2:
                victim = f"m{i - 2}"
                try:
                    status, _ = request(self.port, "DELETE", f"/v1/materials/{victim}", headers=AUTH)
                except (OSError, http.client.HTTPException):
                    self.unknown.add(victim)
                else:
                    if status == 204:
                        self.deleted.add(victim)
                    elif not (status == 404 and victim not in self.created):  # its create died
                        self.statuses.append(("delete", victim, status))
            i += 1
            self.ops = i


KILLS = 4
OPS_BETWEEN_KILLS = 6


def test_killed_workers_are_replaced_and_every_created_material_survives_a_restart(tmp_path):
    data = tmp_path / "data"
    env = {"BRDF_API_TOKEN": TOKEN, "BRDF_DATA_DIR": str(data)}
    killed = []
    with serving(tmp_path, "first", env) as server:
        status, exr = request(server.port, "GET", "/v1/materials/src/table?format=exr&shape=4,4,8")
        assert status == 200
        client = Client(server.port, exr)
        client.start()
        try:
            for k in range(KILLS):
                server.wait(lambda: client.ops >= (k + 1) * OPS_BETWEEN_KILLS or not client.is_alive(),
                            "client progress")
                assert client.is_alive()
                # one worker, then both: whichever is answering the client then dies mid-request
                victims = server.ready_pids()[:1 if k % 2 == 0 else 2]
                # granian stops the server when a worker it has just started dies again (a crash
                # loop): each victim has outlived that window, a condition on its age in /proc
                server.wait(lambda: all(_age(p) > CRASH_LOOP_S for p in victims), "victims past the crash loop window")
                for victim in victims:
                    os.kill(victim, signal.SIGKILL)
                killed.extend(victims)
                # replaced: new processes log that they are ready
                server.wait(lambda: len([p for p in server.ready_pids() if p not in killed]) >= 2,
                            f"workers {victims} replaced")
            done = client.ops
            server.wait(lambda: client.ops >= done + OPS_BETWEEN_KILLS, "client progress after the kills")
        finally:
            client.stop.set()
            client.join(timeout=120)
        assert not client.is_alive()
        assert client.statuses == []  # every answer was 201 or 204, whichever worker gave it
        assert len(client.created) >= KILLS * OPS_BETWEEN_KILLS // 2
    survivors = {m: a for m, a in client.created.items() if m not in client.deleted | client.unknown}
    assert survivors and client.deleted

    with serving(tmp_path, "second", env) as server:
        for material_id, albedo in sorted(survivors.items()):
            status, value = f_normal(server.port, material_id)
            assert status == 200, material_id
            assert value == pytest.approx(albedo / np.pi, rel=1e-3), material_id  # an EXR table: float32 cells
        for material_id in client.deleted:
            assert f_normal(server.port, material_id)[0] == 404, material_id
        for material_id in client.unknown - client.deleted:  # created or not, deleted or not: whole either way
            status, value = f_normal(server.port, material_id)
            expected = albedo_of(int(material_id[1:])) / np.pi
            assert status == 404 or (status == 200 and value == pytest.approx(expected, rel=1e-3)), material_id
        # what the start recovered: whole records, each naming files that exist; no other file
        store, uploads = data / "materials", data / "files"
        assert not [p.name for p in store.iterdir() if p.name.endswith(".tmp")]
        records = [json.loads(p.read_text()) for p in store.glob("*.json")]
        named = {f for r in records for f in r["files"]}
        assert all(Path(f).is_file() for f in named)
        left = {str(p) for p in uploads.iterdir() if not p.name.endswith(".lock")}
        assert left == named
        listed = {e.id for e in SharedStore(store).entries()}
        assert set(survivors) <= listed <= set(survivors) | client.unknown
    assert len(set(killed)) == KILLS + KILLS // 2

"""service.accept: connections spread over the workers sharing a socket (a real server
with 2 workers), and the acceptor itself on one event loop (busy and idle connections,
nothing refused, close, a failing accept)."""

from __future__ import annotations

import asyncio
import errno
import http.client
import json
import re
import socket
import time

import pytest

from brdf.service import accept
from brdf.service.testing import running_server

pytestmark = pytest.mark.timeout(240)


def _requests(conn, route: str) -> int:
    """Requests answered for ``route`` by the process behind ``conn`` (its /metrics)."""
    conn.request("GET", "/metrics")
    resp = conn.getresponse()
    text = resp.read().decode()
    assert resp.status == 200
    pattern = rf'brdf_http_requests_total{{route="{re.escape(route)}",method="GET",status="200"}} (\S+)'
    return int(sum(float(v) for v in re.findall(pattern, text)))


def test_two_connections_opened_together_land_in_two_workers(tmp_path):
    """Each worker counts its own requests: 1 on one connection and 3 on the other are
    seen as 1 and 3 when two processes answer them, as 4 and 4 when one answers both
    (what plain shared-socket accepting did in 6 of 8 starts)."""
    catalog = tmp_path / "catalog.json"
    catalog.write_text(json.dumps([{"id": "white", "spec": {"model": "lambert"}}]))
    with running_server(["--no-builtin", "--catalog", str(catalog), "--workers", "2"], timeout=180) as server:
        host, port = "127.0.0.1", int(server.url.rsplit(":", 1)[1])
        seen = []
        for trial in range(3):  # every trial must spread them: assignment by chance fails 7 in 8
            a = http.client.HTTPConnection(host, port, timeout=30)
            a.connect()
            time.sleep(0.05)  # accepted: a new connection counts as busy until answered
            b = http.client.HTTPConnection(host, port, timeout=30)
            b.connect()
            before_a, before_b = _requests(a, "/v1/models"), _requests(b, "/v1/models")
            for conn, k in ((a, 1), (b, 3)):
                for _ in range(k):
                    conn.request("GET", "/v1/models")
                    r = conn.getresponse()
                    r.read()
                    assert r.status == 200
            seen.append((_requests(a, "/v1/models") - before_a, _requests(b, "/v1/models") - before_b))
            a.close()
            b.close()
        assert seen == [(1, 3)] * 3


class _Answer(asyncio.Protocol):
    """Answers each line with "ok" and is then idle (as service.protocol's ``idle``)."""

    def __init__(self, made):
        self.idle = False
        made.append(self)

    def connection_made(self, transport):
        self.transport = transport

    def data_received(self, data):
        self.transport.write(b"ok\n")
        self.idle = True


def _listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    return sock


async def _connect(port):
    return await asyncio.open_connection("127.0.0.1", port)


async def _until(predicate, seconds=2.0):
    deadline = time.monotonic() + seconds
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.002)


def _run(coro):
    with asyncio.Runner(loop_factory=accept.new_event_loop) as runner:
        return runner.run(coro)


def test_busy_connections_delay_accepting_but_nothing_is_refused():
    async def main():
        made = []
        sock = _listener()
        server = await asyncio.get_running_loop().create_server(lambda: _Answer(made), sock=sock)
        assert isinstance(server, accept.Acceptor)
        port = sock.getsockname()[1]
        r1, w1 = await _connect(port)
        await _until(lambda: len(made) == 1)
        assert server.busy_connections() == 1  # not answered yet
        t0 = time.monotonic()
        r2, w2 = await _connect(port)
        await _until(lambda: len(made) == 2)
        waited = time.monotonic() - t0
        assert waited >= accept.DELAY * 0.9  # no other process: accepted after the wait
        w1.write(b"x\n")
        assert await r1.readline() == b"ok\n"
        assert server.busy_connections() == 1  # the first is idle now, the second is not
        w2.write(b"x\n")
        assert await r2.readline() == b"ok\n"
        assert server.busy_connections() == 0
        t0 = time.monotonic()
        r3, w3 = await _connect(port)  # every connection idle: accepted at once
        await _until(lambda: len(made) == 3)
        assert time.monotonic() - t0 < accept.DELAY * 0.9
        for w in (w1, w2, w3):
            w.close()
        await _until(lambda: server.busy_connections() == 0 and all(p.transport.is_closing() for p in made))
        server.close()
        await server.wait_closed()
        sock.close()

    _run(main())


def test_close_stops_accepting():
    async def main():
        made = []
        sock = _listener()
        server = await asyncio.get_running_loop().create_server(lambda: _Answer(made), sock=sock)
        port = sock.getsockname()[1]
        server.close()
        await asyncio.wait_for(server.wait_closed(), 1.0)
        assert not server.is_serving()
        _, w = await _connect(port)  # the backlog takes it; this process does not
        await asyncio.sleep(0.1)
        assert made == []
        w.close()
        sock.close()

    _run(main())


class _FailingOnce(socket.socket):
    """A listening socket whose first accept fails as when file descriptors run out."""

    calls = 0

    def accept(self):
        type(self).calls += 1
        if type(self).calls == 1:
            raise OSError(errno.EMFILE, "Too many open files")
        return super().accept()


def test_a_failing_accept_pauses_instead_of_spinning(monkeypatch):
    monkeypatch.setattr(accept, "ERROR_PAUSE", 0.2)

    async def main():
        made = []
        sock = _FailingOnce(socket.AF_INET, socket.SOCK_STREAM)
        sock.bind(("127.0.0.1", 0))
        server = await asyncio.get_running_loop().create_server(lambda: _Answer(made), sock=sock)
        t0 = time.monotonic()
        r, w = await _connect(sock.getsockname()[1])
        await _until(lambda: len(made) == 1)
        assert time.monotonic() - t0 >= 0.18  # paused after the error, then accepted
        assert _FailingOnce.calls == 2  # not retried in a loop while paused
        w.write(b"x\n")
        assert await r.readline() == b"ok\n"
        w.close()
        server.close()
        sock.close()

    _run(main())


def test_host_and_port_servers_are_the_loops_own():
    async def main():
        server = await asyncio.get_running_loop().create_server(asyncio.Protocol, "127.0.0.1", 0)
        assert not isinstance(server, accept.Acceptor)
        server.close()
        await server.wait_closed()

    _run(main())


def test_the_cli_runs_several_workers_on_the_acceptor_loop(monkeypatch, tmp_path):
    import os

    import uvicorn

    from brdf.service import cli

    monkeypatch.setenv("BRDF_DATA_DIR", str(tmp_path))

    def serve(*args):
        given = {}
        monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: given.update(kw))
        saved = dict(os.environ)
        try:
            assert cli.main(["serve", "--no-builtin", *args]) == 0
        finally:  # serve passes its settings to workers through the environment
            os.environ.clear()
            os.environ.update(saved)
        return given

    several, one = serve("--workers", "2"), serve()
    assert several["loop"] == accept.LOOP_PATH and one["loop"] == "auto"
    assert uvicorn.Config("brdf.service.app:create_app", loop=several["loop"]).get_loop_factory() is accept.new_event_loop
    assert several["log_config"]["loggers"]["brdf.service"]["handlers"] == ["default"]

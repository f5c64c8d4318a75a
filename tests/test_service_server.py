"""The HTTP server under ``brdf serve`` (granian) and its settings.

* the settings map onto granian's documented options: ASGI with lifespan, the app factory,
  a request head of at most :data:`brdf.service.cli.HEAD_MAX_BYTES`, ``BRDF_HEAD_TIMEOUT_S``
  as the head read timeout, ``BRDF_MAX_CONNECTIONS`` as the backpressure, keep-alive on,
  killed workers started again;
* over raw sockets against a started server: heads within the bound are answered whatever
  way they arrive (one write or trickled), heads beyond it are 431; one connection carries
  several requests (keep-alive); a connection idle for ``BRDF_HEAD_TIMEOUT_S`` is closed;
* the service's own log lines (a worker's ready line) go to stderr, as before the switch.

Every wait is a socket timeout or a bounded poll; nothing is timed.
"""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from brdf.service import cli
from brdf.service.app import READY_LOG
from brdf.service.settings import Settings
from brdf.service.testing import free_port, running_server, wait_healthy

pytestmark = pytest.mark.timeout(300)

HEAD_TIMEOUT_S = 1
#: seconds any one read may wait: far beyond the head timeout given to the server
WAIT_S = 30
HEALTHZ = b"GET /healthz HTTP/1.1\r\nHost: x\r\n"


def test_settings_map_onto_granians_options():
    from granian.constants import Interfaces, RuntimeModes

    options = cli.granian_options(Settings(head_timeout_s=2.5, max_connections=7, workers=3, port=1234,
                                           log_level="WARNING"))
    assert options["interface"] == Interfaces.ASGI  # with lifespan (not "asginl")
    assert options["factory"] is True and options["respawn_failed_workers"] is True
    assert (options["workers"], options["port"], options["backpressure"]) == (3, 1234, 7)
    http1 = options["http1_settings"]
    assert (http1.header_read_timeout, http1.max_buffer_size, http1.keep_alive) == (2500, cli.HEAD_MAX_BYTES, True)
    assert options["runtime_mode"] == RuntimeModes.st  # one I/O thread per worker
    assert options["log_level"] == "warning"
    assert options["log_dictconfig"]["loggers"]["brdf.service"]["level"] == "WARNING"


def test_the_head_timeout_is_read_from_the_environment(monkeypatch):
    monkeypatch.setenv("BRDF_HEAD_TIMEOUT_S", "2.5")
    assert Settings().head_timeout_s == 2.5
    assert Settings().env()["BRDF_HEAD_TIMEOUT_S"] == "2.5"


def test_an_unknown_log_level_is_a_usage_error(monkeypatch, capsys):
    monkeypatch.setenv("BRDF_LOG_LEVEL", "chatty")
    assert cli.main(["serve"]) == 2
    assert "log_level" in capsys.readouterr().err


@pytest.fixture(scope="module")
def port():
    with running_server(["--no-builtin"], env={"BRDF_HEAD_TIMEOUT_S": str(HEAD_TIMEOUT_S)}, timeout=240) as server:
        yield int(server.url.rsplit(":", 1)[1])


def _connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=WAIT_S)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return s


def _status(s: socket.socket) -> int:
    """The status of one answer read whole from ``s`` (its body by Content-Length)."""
    f = s.makefile("rb")
    line = f.readline()
    assert line.startswith(b"HTTP/1.1 "), line
    length = 0
    while (header := f.readline()) not in (b"\r\n", b""):
        name, _, value = header.decode("latin-1").partition(":")
        if name.strip().lower() == "content-length":
            length = int(value)
    f.read(length)
    return int(line.split()[1])


def _head_of(size: int) -> bytes:
    """A GET /healthz head of exactly ``size`` bytes (one padding field)."""
    pad = size - len(HEALTHZ) - len(b"X-Pad: \r\n\r\n")
    return HEALTHZ + b"X-Pad: " + b"a" * pad + b"\r\n\r\n"


@pytest.mark.parametrize("piece", [None, 1000], ids=["one write", "trickled"])
def test_heads_within_the_bound_are_answered_and_beyond_it_431(port, piece):
    for size, expected in ((cli.HEAD_MAX_BYTES - 1024, 200), (64 * 1024 + 1, 431), (1 << 20, 431)):
        head = _head_of(size)
        with _connect(port) as s:
            try:
                for i in range(0, len(head), piece or len(head)):
                    s.sendall(head[i:i + (piece or len(head))])
            except (BrokenPipeError, ConnectionResetError):
                pass  # refused before all of it was sent: the answer is still there to read
            assert _status(s) == expected, size


def test_a_connection_carries_several_requests_then_closes_when_idle(port):
    with _connect(port) as s:
        for _ in range(3):
            s.sendall(HEALTHZ + b"\r\n")
            assert _status(s) == 200
        try:  # idle for BRDF_HEAD_TIMEOUT_S: closed by the server within the socket timeout
            assert s.recv(1) == b""
        except ConnectionResetError:
            pass


def test_the_service_logs_to_stderr(tmp_path):
    port = free_port()
    out, err = tmp_path / "stdout", tmp_path / "stderr"
    with out.open("wb") as o, err.open("wb") as e:
        proc = subprocess.Popen([sys.executable, "-m", "brdf.service.cli", "serve", "--no-builtin",
                                 "--host", "127.0.0.1", "--port", str(port)],
                                stdin=subprocess.DEVNULL, stdout=o, stderr=e)
        try:
            wait_healthy(f"http://127.0.0.1:{port}", 240, proc)
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    assert READY_LOG in err.read_text()
    assert READY_LOG not in out.read_text()

"""Start a real server in a subprocess on a free loopback port (tests and benchmarks).

>>> with running_server(["--no-builtin", "--catalog", path]) as server:
...     httpx.get(server.url + "/healthz")
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
import typing
import urllib.request

__all__ = ["Running", "free_port", "metric_values", "running_server", "wait_healthy", "worker_pids"]


@dataclasses.dataclass(frozen=True)
class Running:
    """A started server: its base URL and process (``pid``; workers are its children), and
    the file its output goes to (``log``)."""

    url: str
    process: subprocess.Popen
    log: typing.Any = None

    @property
    def pid(self) -> int:
        return self.process.pid

    def worker_pids(self) -> list[int]:
        """:func:`worker_pids` of this server's log."""
        return worker_pids(self.log)


def metric_values(text: str) -> dict:
    """A Prometheus text exposition (``/metrics``) as ``{(sample name, ((label, value), ...)):
    value}``, labels sorted, read by prometheus_client's parser."""
    from prometheus_client.parser import text_string_to_metric_families

    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for family in text_string_to_metric_families(text) for s in family.samples}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_healthy(url: str, timeout: float, proc: subprocess.Popen | None = None, path: str = "/healthz") -> None:
    """Poll ``url + path`` until it answers 200; ``RuntimeError`` on timeout or exit."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"server exited with status {proc.returncode} before answering {path}")
        try:
            with urllib.request.urlopen(url + path, timeout=1.0) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.05)
    raise RuntimeError(f"server did not answer {path} within {timeout} s")


@contextlib.contextmanager
def running_server(args=(), env=None, timeout: float = 60.0, ready_path: str = "/healthz",
                   command=None, port: int | None = None, cwd=None):
    """Run ``brdf serve --host 127.0.0.1 --port P *args``; yield a :class:`Running`; stop it.

    ``command`` replaces the default ``python -m brdf.service.cli serve`` (e.g. the installed
    ``brdf`` script), run in ``cwd`` (default: this process's folder). With several workers
    (``--workers N`` or ``BRDF_WORKERS``) it also waits until every worker has logged that it
    is ready, so that connections opened next may go to any of them. The process is always
    terminated (killed after 10 s).
    """
    port = port or free_port()
    base = list(command) if command else [sys.executable, "-m", "brdf.service.cli", "serve"]
    full_env = {**os.environ, **(env or {})}
    log = tempfile.TemporaryFile()  # a file, not a pipe: a chatty server never blocks on it
    proc = subprocess.Popen([*base, "--host", "127.0.0.1", "--port", str(port), *args], env=full_env, cwd=cwd,
                            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{port}"
        try:
            wait_healthy(url, timeout, proc, ready_path)
            _wait_workers(log, _workers(args, full_env), timeout, proc)
        except RuntimeError as e:
            _stop(proc)
            log.seek(0)
            raise RuntimeError(f"{e}: {log.read().decode(errors='replace')[-2000:]}") from None
        yield Running(url, proc, log)
    finally:
        _stop(proc)
        log.close()


def _workers(args, env) -> int:
    args = list(args)
    for i, a in enumerate(args):
        if a == "--workers" and i + 1 < len(args):
            return int(args[i + 1])
        if a.startswith("--workers="):
            return int(a.split("=", 1)[1])
    return int(env.get("BRDF_WORKERS", 1))


def _wait_workers(log, workers: int, timeout: float, proc: subprocess.Popen) -> None:
    """Wait until ``workers`` processes have logged :data:`brdf.service.app.READY_LOG`."""
    from .app import READY_LOG

    if workers <= 1:
        return
    marker = READY_LOG.encode()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        # pread: the server shares this file's offset, which must not move
        if os.pread(log.fileno(), 1 << 24, 0).count(marker) >= workers:
            return
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with status {proc.returncode} before {workers} workers were ready")
        time.sleep(0.05)
    raise RuntimeError(f"{workers} workers were not ready within {timeout} s")


def worker_pids(log) -> list[int]:
    """Pids of the processes that logged :data:`brdf.service.app.READY_LOG` in ``log`` (the
    server's output file) and are still running, in the order they became ready (a worker
    that the server started again logs again under its new pid)."""
    from .app import READY_LOG

    text = os.pread(log.fileno(), 1 << 24, 0).decode(errors="replace")
    pids = [int(m) for m in re.findall(re.escape(READY_LOG) + r" (\d+)", text)]
    return [p for p in dict.fromkeys(pids) if os.path.exists(f"/proc/{p}")]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)

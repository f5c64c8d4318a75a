"""Limits on what a material file may make a reader allocate or run, and a child process
that enforces them.

A file can be far smaller than what it asks for: an EXR header may declare thousands of
channels or a data window whose ZIP chunks inflate a thousandfold, an ONNX graph may loop
2^62 times. The readers check a file's declared sizes against these limits and against
the file's own length before they allocate; what cannot be bounded by reading (the first
run of a graph) runs in a child process with an address-space, CPU-time and wall-clock
limit (:func:`run_limited`), killed when the wall clock runs out.

Defaults (each a keyword argument of the function that applies it):

========================  =========  ================================================
name                      default    why
========================  =========  ================================================
EXR_MAX_CHANNELS          64         a spectral table has one channel per wavelength
EXR_MAX_DECODED_BYTES     256 MiB    pixels after decompression
EXR_MAX_RATIO             1024       decoded bytes / file bytes: deflate's own bound is
                                     1032:1, a real 90x90x180 RGB table is 1.0
                                     (measured MERL-like data) to 480 (all zeros)
ONNX_MAX_NODES            4096       a ``brdf fit`` graph of 3 layers has 70 nodes
ONNX_MAX_INITIALIZER_MB   16         all weights together (a 2048x2048 layer)
ONNX_MAX_CHANNELS         64         as EXR
CHILD_TIMEOUT_S           60         wall clock of the child, interpreter start included
CHILD_CPU_S               30         CPU seconds of the child
CHILD_MEMORY_BYTES        512 MiB    address space the child may add after its imports
                                     (a shipped fit's first run needs less than 64 MiB)
========================  =========  ================================================
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys

MIB = 1 << 20

EXR_MAX_CHANNELS = 64
EXR_MAX_DECODED_BYTES = 256 * MIB
EXR_MAX_RATIO = 1024.0

ONNX_MAX_NODES = 4096
ONNX_MAX_INITIALIZER_BYTES = 16 * MIB
ONNX_MAX_CHANNELS = 64

CHILD_TIMEOUT_S = 60.0
CHILD_CPU_S = 30
CHILD_MEMORY_BYTES = 512 * MIB

#: the child's answer is one JSON line on stdout, at most this long
_ANSWER_BYTES = 64 * 1024


class LimitExceeded(ValueError):
    """A file that asks for more than a limit allows (the message names the file)."""


def _address_space() -> int:
    """This process's current virtual memory size in bytes (Linux ``/proc``), 0 if unknown."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def apply_child_limits(memory_bytes: int, cpu_s: int) -> None:
    """In the child: allow ``memory_bytes`` of address space beyond what is mapped now and
    ``cpu_s`` CPU seconds beyond those used so far (the kernel sends SIGXCPU, then SIGKILL)."""
    limit = _address_space() + int(memory_bytes)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    used = resource.getrusage(resource.RUSAGE_SELF)
    cpu = int(used.ru_utime + used.ru_stime) + 1 + int(cpu_s)
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))


def run_limited(module: str, args: list[str], name: str, *, timeout_s: float = CHILD_TIMEOUT_S,
                cpu_s: int = CHILD_CPU_S, memory_bytes: int = CHILD_MEMORY_BYTES) -> dict:
    """Run ``python -m module --memory M --cpu S args...`` and return the JSON object it
    prints; ``LimitExceeded``/``ValueError`` naming ``name`` when it runs past
    ``timeout_s`` (it is killed), is killed for CPU time or memory, or reports an error.

    The child must call :func:`apply_child_limits` before touching the file and print one
    JSON line: ``{"ok": true, ...}`` or ``{"ok": false, "error": message}``.
    """
    cmd = [sys.executable, "-m", module, "--memory", str(int(memory_bytes)), "--cpu", str(int(cpu_s)), *args]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            env=env, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise LimitExceeded(f"{name}: checking it ran past the time limit of {timeout_s:g} s") from None
    if proc.returncode < 0:
        sig = -proc.returncode
        if sig == signal.SIGXCPU:
            raise LimitExceeded(f"{name}: checking it ran past the CPU limit of {cpu_s} s")
        raise LimitExceeded(f"{name}: checking it was stopped by signal {signal.Signals(sig).name} "
                            f"(the memory limit is {memory_bytes / MIB:g} MiB)")
    try:
        answer = json.loads(out[:_ANSWER_BYTES].decode().strip().splitlines()[-1])
    except (UnicodeDecodeError, json.JSONDecodeError, IndexError):
        raise ValueError(f"{name}: the check ended (status {proc.returncode}) without an answer") from None
    if not answer.get("ok"):
        error = str(answer.get("error", "rejected"))
        raise (LimitExceeded if answer.get("limit") else ValueError)(f"{name}: {error}")
    return answer

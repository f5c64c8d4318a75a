"""Process settings of the server (service.tuning): idle thread pools set to sleep without
overriding what the environment says, and glibc's thresholds raised where it is glibc."""

from __future__ import annotations

import os

import pytest

from brdf.service import tuning


def test_idle_thread_pools_are_quieted_without_overriding_the_environment(monkeypatch):
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.setenv("OPENBLAS_THREAD_TIMEOUT", "12")
    tuning.quiet_idle_threads()
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    assert os.environ["OPENBLAS_THREAD_TIMEOUT"] == "12"


def _glibc() -> bool:
    try:
        return os.confstr("CS_GNU_LIBC_VERSION") is not None
    except (ValueError, OSError):
        return False


@pytest.mark.skipif(not _glibc(), reason="the C library is not glibc")
def test_glibc_takes_the_thresholds():
    assert tuning.keep_freed_memory() is True

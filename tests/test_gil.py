"""The compiled kernels release the GIL while they run.

The service runs model work in worker threads so that its event loop goes on receiving
bodies, sending answers and answering ``/healthz``; a kernel that held the GIL would
freeze the loop for the whole batch.
"""

from __future__ import annotations

import importlib
import threading
import time

import numpy as np
import pytest
from numba.core.dispatcher import Dispatcher

from brdf import models

KERNEL_MODULES = ["brdf.models.kernels.directions", "brdf.models.kernels.distributions",
                  "brdf.models.kernels.empirical", "brdf.models.kernels.fresnel", "brdf.models.kernels.halfdiff",
                  "brdf.models.kernels.lobes", "brdf.models.kernels.microfacet", "brdf.models.kernels.results",
                  "brdf.models.kernels.special", "brdf.models.kernels.warps", "brdf.tabulate.neural.network",
                  "brdf.tabulate.tables.lookup", "brdf.tabulate.sampling.kernels"]


def test_every_kernel_entry_point_is_compiled_without_the_gil():
    entry = {}
    for name in KERNEL_MODULES:
        for attr, obj in vars(importlib.import_module(name)).items():
            if isinstance(obj, Dispatcher) and obj.targetoptions.get("inline") != "always":
                entry[f"{name}.{attr}"] = obj.targetoptions.get("nogil", False)
    assert len(entry) >= 10  # the modules' kernels were found
    assert [k for k, nogil in entry.items() if not nogil] == []


def _longest_pause(work, calls: int = 3) -> list[tuple[float, float]]:
    """(duration, longest pause of a Python thread) for each of ``calls`` runs of ``work``
    in another thread. With the GIL held, the pause is the whole run."""
    runs = []

    def run():
        for _ in range(calls):
            t0 = time.perf_counter()
            work()
            runs.append((t0, time.perf_counter()))

    worker = threading.Thread(target=run)
    ticks = []
    worker.start()
    while worker.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0)
    worker.join()
    ticks = np.array(ticks)
    out = []
    for t0, t1 in runs:
        edges = np.concatenate([[t0], ticks[(ticks > t0) & (ticks < t1)], [t1]])
        out.append((t1 - t0, float(np.diff(edges).max())))
    return out


def _directions(rng, n):
    w = rng.normal(size=(n, 3)) * 3.0  # not unit: every row is normalised
    w[:, 2] = np.abs(w[:, 2])
    return w


@pytest.mark.timeout(120)
def test_python_threads_run_while_a_batch_is_evaluated(rng):
    """A large GGX batch (parallel kernels) and the serial path of the direction kernel
    on a long batch: the other thread's longest pause is a small part of each run."""
    from brdf.models.kernels import directions

    brdf = models.from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Au"})
    wi, wo = _directions(rng, 1 << 21), _directions(rng, 1 << 21)
    brdf.eval(wi[:10], wo[:10])  # compiled before timing
    directions._pair(wi[:10], wo[:10], False)
    for label, work in (("GGX eval", lambda: brdf.eval(wi, wo)),
                        ("serial direction kernel", lambda: directions._pair(wi, wo, False))):
        for duration, pause in _longest_pause(work):
            assert pause < 0.5 * duration, f"{label}: a {duration:.3f} s run paused the other thread {pause:.3f} s"

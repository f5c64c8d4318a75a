"""Section ``models``: eval / pdf / eval_pdf / sample throughput of every model case, as a
user's plain Python process gets it.

The measurements run in a child process started with the user's environment minus the
variables this benchmark sets for the service's sake (``brdf.service.tuning.QUIET``:
``OMP_WAIT_POLICY=PASSIVE`` and ``OPENBLAS_THREAD_TIMEOUT``) and without the service's
allocator settings (``keep_freed_memory``): ``from_spec(spec).eval(wi, wo)`` and nothing
else, as the issue's figures were taken. For each case of ``tests/model_cases.py`` the same
random batch (``n`` direction pairs drawn uniformly over the hemisphere, and ``n`` uniform
triples) goes through ``eval``, ``pdf``, ``eval_pdf`` and ``sample``: the rate of the
first call in the process (which also loads the compiled kernels from numba's cache and
touches fresh output pages) and the best of ``repeats`` calls after it. Kernels use all
the machine's cores (numba's default thread count).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from . import Context, section
from .report import table

#: throughput targets (queries/second) of the analytic models' compiled kernels (issue 17;
#: Beckmann's exact visible-slope sampling may stay below, reported)
TARGET = {"eval": 20e6, "sample": 8e6}
ANALYTIC = ("lambert", "phong", "phong-normalized", "blinn-phong", "ward", "ashikhmin-shirley",
            "oren-nayar", "microfacet", "cook-torrance", "blinn-torrance-sparrow")
OPS = ("eval", "pdf", "eval_pdf", "sample")
_ROOT = Path(__file__).resolve().parents[1]


def _plain_env() -> dict:
    """The environment of a user's plain process: this one's, less what the bench sets."""
    from brdf.service.tuning import QUIET

    env = {k: v for k, v in os.environ.items() if not (k in QUIET and v == QUIET[k])}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(_ROOT), env.get("PYTHONPATH")) if p)
    return env


def _child(n: int, repeats: int, seed: int) -> None:
    """Measure every case in this (plain) process; print one JSON object per line."""
    import time

    import numpy as np

    from brdf import models

    from .cases import load as load_cases

    cases = load_cases()
    rng = np.random.default_rng(seed)

    def hemisphere(k):
        z = rng.random(k)
        phi = 2 * np.pi * rng.random(k)
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)

    wi, wo, u = hemisphere(n), hemisphere(n), rng.random((n, 3))
    registered = cases.registered()
    for case in cases.all_cases():
        if case.model not in registered:
            print(json.dumps({"id": case.id, "model": case.model, "missing": True}), flush=True)
            continue
        try:
            brdf = models.from_spec(cases.resolve(dict(case.spec)))
        except ValueError as e:
            print(json.dumps({"id": case.id, "model": case.model, "error": str(e)}), flush=True)
            continue
        calls = {"eval": lambda: brdf.eval(wi, wo), "pdf": lambda: brdf.pdf(wi, wo),
                 "eval_pdf": lambda: brdf.eval_pdf(wi, wo), "sample": lambda: brdf.sample(wo, u)}
        row = {"id": case.id, "model": case.model, "label": case.label}
        for op, call in calls.items():
            t0 = time.perf_counter()
            call()
            first = time.perf_counter() - t0
            best = float("inf")
            for _ in range(repeats):
                t0 = time.perf_counter()
                call()
                best = min(best, time.perf_counter() - t0)
            row[op] = n / best
            row[op + "_first"] = n / first
        print(json.dumps(row), flush=True)


def _measure(ctx: Context) -> list[dict]:
    code = (f"from bench.models import _child; _child({ctx.n}, {ctx.repeats}, {ctx.seed})")
    proc = subprocess.run([sys.executable, "-c", code], env=_plain_env(), cwd=_ROOT,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"models benchmark child failed:\n{proc.stderr[-3000:]}")
    return [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]


@section("models", "Analytic and data-driven models: eval / pdf / eval_pdf / sample throughput")
def run(ctx: Context) -> str:
    results = _measure(ctx)
    rows, missing, notes = [], [], []
    slowest: dict[str, dict[str, float]] = {}
    for r in results:
        if r.get("missing"):
            missing.append(r["model"])
            continue
        if "error" in r:
            notes.append(f"- `{r['id']}`: could not be built ({r['error']})")
            continue
        print(f"  {r['id']}: " + ", ".join(f"{op} {r[op] / 1e6:.2f}" for op in OPS) + " M/s",
              file=sys.stderr, flush=True)
        rows.append([r["model"], r["label"], *(r[op] / 1e6 for op in OPS), r["eval_first"] / 1e6])
        if r["model"] in ANALYTIC:
            s = slowest.setdefault(r["model"], {op: float("inf") for op in TARGET})
            for op in TARGET:
                s[op] = min(s[op], r[op])
    out = [
        f"{ctx.n:,} random direction pairs (uniform over the hemisphere) per call, in a plain "
        "child process (no tuning variables, default allocator); rates in millions of queries "
        f"per second, best of {ctx.repeats} after a first call; `first eval` is the first call "
        "in the process (it includes loading the compiled kernels from numba's cache).",
        "",
        table(["model", "case", "eval M/s", "pdf M/s", "eval_pdf M/s", "sample M/s", "first eval M/s"], rows),
        "",
        f"Targets (slowest case of each analytic model): eval >= {TARGET['eval'] / 1e6:g} M/s, "
        f"sample >= {TARGET['sample'] / 1e6:g} M/s:",
    ]
    for model in ANALYTIC:
        got = slowest.get(model)
        if got is None:
            out.append(f"- `{model}`: not measured (model not registered)")
            continue
        verdicts = ", ".join(f"{op} {got[op] / 1e6:.1f} M/s {'met' if got[op] >= TARGET[op] else 'NOT met'}"
                             for op in TARGET)
        out.append(f"- `{model}`: {verdicts}")
    if missing:
        out += ["", "Not registered yet (no figures): " + ", ".join(f"`{m}`" for m in sorted(set(missing)))]
    if notes:
        out += [""] + notes
    return "\n".join(out)

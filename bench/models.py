"""Section ``models``: eval / pdf / sample throughput of every model case.

For each case of ``tests/model_cases.py`` the same random batch (``n`` direction pairs drawn
uniformly over the hemisphere, and ``n`` uniform triples) is run through ``eval``, ``pdf``
and ``sample``. A model that has compiled kernels (``backend = "numba"``, parallel over the
machine's cores) is measured beside its plain numpy path (``backend = "numpy"``) in the same
run; a model whose only implementation is numpy is the baseline itself. numpy paths run on
``threads`` row blocks at once (numpy releases the GIL in array operations), so both use
every core. Rates are queries per second from the best of ``repeats`` runs after a warm-up
(which also triggers numba compilation).
"""

from __future__ import annotations

import sys

import numpy as np

from brdf import models as _models

from . import Context, section
from .cases import load as load_cases
from .report import table
from .timing import best_time, split_threads

#: throughput targets (queries/second) of the compiled microfacet kernels
TARGETS = {"microfacet": {"eval": 20e6, "sample": 10e6}}


def _hemisphere(rng, n):
    z = rng.random(n)
    phi = 2 * np.pi * rng.random(n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _implementations(brdf):
    """[(label, backend or None)] to measure for ``brdf``."""
    default = getattr(brdf, "backend", None)
    if default is None:
        return [("numpy (only implementation: the baseline)", None)]
    impls = [(default, default)]
    if default != "numpy":
        impls.append(("numpy", "numpy"))
    return impls


def _measure(brdf, backend, wi, wo, u, ctx):
    if backend is not None:
        brdf.backend = backend
    threads = ctx.threads if backend in (None, "numpy") else 1  # compiled kernels thread themselves
    ops = {
        "eval": split_threads(brdf.eval, (wi, wo), threads),
        "pdf": split_threads(brdf.pdf, (wi, wo), threads),
        "sample": split_threads(brdf.sample, (wo, u), threads),
    }
    # compile (numba) on a small batch first, so that the warm-up run is not the compile
    brdf.eval(wi[:64], wo[:64]); brdf.pdf(wi[:64], wo[:64]); brdf.sample(wo[:64], u[:64])
    return {k: wi.shape[0] / best_time(f, ctx.repeats, warmup=1) for k, f in ops.items()}


@section("models", "Analytic and data-driven models: eval / pdf / sample throughput")
def run(ctx: Context) -> str:
    cases = load_cases()
    rng = np.random.default_rng(ctx.seed)
    wi, wo = _hemisphere(rng, ctx.n), _hemisphere(rng, ctx.n)
    u = rng.random((ctx.n, 3))
    registered = cases.registered()
    rows, missing, notes = [], [], []
    achieved: dict[str, dict[str, float]] = {}
    for case in cases.all_cases():
        if case.model not in registered:
            missing.append(case.model)
            continue
        try:
            brdf = _models.from_spec(cases.resolve(dict(case.spec)))
        except ValueError as e:
            notes.append(f"- `{case.id}`: could not be built ({e})")
            continue
        results = {}
        for label, backend in _implementations(brdf):
            r = _measure(brdf, backend, wi, wo, u, ctx)
            print(f"  {case.id} [{backend or 'numpy'}]: eval {r['eval'] / 1e6:.2f}, pdf {r['pdf'] / 1e6:.2f},"
                  f" sample {r['sample'] / 1e6:.2f} M/s", file=sys.stderr, flush=True)
            results[label] = r
            rows.append([case.model, case.label, label,
                         r["eval"] / 1e6, r["pdf"] / 1e6, r["sample"] / 1e6])
            if case.model in TARGETS and backend == getattr(type(brdf), "backend", None):
                best = achieved.setdefault(case.model, {"eval": np.inf, "sample": np.inf})
                for op in best:
                    best[op] = min(best[op], r[op])
        if "numpy" in results and len(results) > 1:
            fast = next(v for k, v in results.items() if k != "numpy")
            base = results["numpy"]
            rows[-2].append(f"{fast['eval'] / base['eval']:.1f}x / {fast['sample'] / base['sample']:.1f}x")
            rows[-1].append("1x")
        else:
            rows[-1].append("(baseline)")
    out = [
        f"{ctx.n:,} random direction pairs (uniform over the hemisphere) per call; "
        f"rates in millions of queries per second, best of {ctx.repeats}; "
        f"numpy paths on {ctx.threads} thread blocks, numba kernels parallel over their own threads.",
        "",
        table(["model", "case", "implementation", "eval M/s", "pdf M/s", "sample M/s",
               "speed-up eval / sample"], rows),
        "",
        "Targets:",
    ]
    for model, target in TARGETS.items():
        got = achieved.get(model)
        if got is None:
            out.append(f"- `{model}`: not measured (model not registered)")
            continue
        for op, want in target.items():
            verdict = "met" if got[op] >= want else "NOT met"
            out.append(f"- `{model}` {op} >= {want / 1e6:g} M/s (slowest case): "
                       f"{got[op] / 1e6:.1f} M/s, {verdict}")
    if missing:
        out.append("")
        out.append("Not registered yet (no figures): " + ", ".join(f"`{m}`" for m in sorted(set(missing))))
    if notes:
        out += [""] + notes
    return "\n".join(out)

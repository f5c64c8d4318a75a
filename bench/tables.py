"""Section ``tables``: half-angle table lookups, MERL loading and baking.

* eval (linear and nearest) of a 90x90x180 MERL file -- made from the neural fit of a real
  MERL material -- through the compiled kernel (numba, parallel over its own threads),
  measured beside a straightforward numpy trilinear lookup (half/difference angles,
  8 gathers, no not-measured handling) on ``threads`` row blocks in the same run;
* loading that MERL file (``tabulate.load``), best of ``repeats``;
* baking 90x90x180 from an analytic model, without and with the stored error estimate.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from . import Context, section
from .report import table
from .timing import best_time, split_threads

TARGETS = {"eval": 10e6, "load_s": 0.3, "bake_s": 2.0}
BAKE_SPEC = {"model": "microfacet", "distribution": "ggx", "alpha": 0.2,
             "eta": [0.27, 0.68, 1.22], "k": [3.6, 2.6, 2.3]}


def _hemisphere(rng, n):
    z = rng.random(n)
    phi = 2 * np.pi * rng.random(n)
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def numpy_trilinear(values, wi, wo):
    """The straightforward numpy lookup the kernel is compared with (sqrt mapping)."""
    from brdf.models.halfdiff import to_halfdiff

    nh, nd, npd, _ = values.shape
    th, _, td, pd = to_halfdiff(wi, wo)
    pd = np.where(pd < 0, pd + np.pi, pd)
    uh = np.clip(np.sqrt(th / (np.pi / 2)) * nh - 0.5, 0, nh - 1)
    ud = np.clip(td / (np.pi / 2) * nd - 0.5, 0, nd - 1)
    up = pd / np.pi * npd - 0.5
    i0 = np.minimum(uh.astype(np.int64), nh - 2)
    j0 = np.minimum(ud.astype(np.int64), nd - 2)
    k = np.floor(up)
    th_, td_, tp = (uh - i0)[:, None], (ud - j0)[:, None], (up - k)[:, None]
    k0 = k.astype(np.int64) % npd
    k1 = (k0 + 1) % npd
    out = 0.0
    for a, wa in ((i0, 1 - th_), (i0 + 1, th_)):
        for b, wb in ((j0, 1 - td_), (j0 + 1, td_)):
            out = out + wa * wb * ((1 - tp) * values[a, b, k0] + tp * values[a, b, k1])
    return out


@section("tables", "Half-angle tables: eval of a MERL file, loading, baking")
def run(ctx: Context) -> str:
    from brdf import models
    from brdf import tabulate

    rng = np.random.default_rng(ctx.seed)
    n = ctx.n
    wi, wo = _hemisphere(rng, n), _hemisphere(rng, n)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "chrome.binary"
        tabulate.bake({"model": "nbrdf", "material": "chrome"}, error_pairs=0).save(path)
        load_s = best_time(lambda: tabulate.load(path), ctx.repeats, warmup=1)
        t = tabulate.load(path)
    rows = []
    rates = {}
    for interp in ("linear", "nearest"):
        tab = t.with_interpolation(interp)
        tab.eval(wi[:64], wo[:64])  # compile
        rates[interp] = n / best_time(lambda: tab.eval(wi, wo), ctx.repeats)
        rows.append([f"table eval ({interp}), numba kernel", rates[interp] / 1e6, ""])
    np_fn = split_threads(lambda a, b: numpy_trilinear(t.values, a, b), (wi, wo), ctx.threads)
    np_rate = n / best_time(np_fn, ctx.repeats)
    rows.append([f"numpy trilinear lookup ({ctx.threads} thread blocks)", np_rate / 1e6,
                 f"kernel (linear) {rates['linear'] / np_rate:.1f}x"])
    try:
        brdf = models.from_spec(BAKE_SPEC)
        label = "microfacet GGX alpha 0.2"
    except ValueError:
        brdf = models.from_spec({"model": "lambert"})
        label = "lambert"
    tabulate.bake(brdf, shape=(8, 8, 16))  # warm up
    bake_s = best_time(lambda: tabulate.bake(brdf, error_pairs=0), max(1, ctx.repeats // 2), warmup=0)
    t0 = time.perf_counter()
    tabulate.bake(brdf)
    bake_err_s = time.perf_counter() - t0
    out = [
        f"{n:,} random direction pairs (uniform over the hemisphere); rates in millions of "
        f"queries per second, best of {ctx.repeats}.",
        "",
        table(["lookup", "M queries/s", "note"], rows),
        "",
        table(["operation", "seconds"], [
            ["load 90x90x180 MERL .binary", load_s],
            [f"bake 90x90x180 from {label} (no error estimate)", bake_s],
            [f"bake 90x90x180 from {label} (with 2^18-pair error estimate)", bake_err_s],
        ]),
        "",
        "Targets:",
        f"- table eval (linear) >= 10 M/s: {rates['linear'] / 1e6:.1f} M/s, "
        f"{'met' if rates['linear'] >= TARGETS['eval'] else 'NOT met'}",
        f"- loading a MERL file <= 0.3 s: {load_s:.3f} s, {'met' if load_s <= TARGETS['load_s'] else 'NOT met'}",
        f"- baking 90x90x180 from an analytic model <= 2 s: {bake_s:.2f} s, "
        f"{'met' if bake_s <= TARGETS['bake_s'] else 'NOT met'}",
    ]
    return "\n".join(out)

"""Section ``sampling``: the table sampler (tabulate.sampling) on 90x90x180 tables.

For Lambert, GGX alpha 0.03 / 0.3 and Cook-Torrance copper (baked) and the 12 real MERL
materials (neural fits baked on the MERL grid, written as MERL ``.binary`` and read back):
the structure's build time and memory beside the table's values, the sampling efficiency
eta = E[w]^2 / E[w^2] of the weight's luminance at theta_o = 0, 30, 60, 80 deg beside cosine
sampling's, and the table's own error E (tabulate.metrics) against its source. Then sample
and pdf throughput (fused numba kernels, parallel over numba's threads) on chrome, n random
views and uniforms. ``--quick`` measures 4 materials with fewer samples.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from . import Context, section
from .report import table
from .timing import best_time

TARGETS = {"build_s": 2.0, "memory_ratio": 2.0, "rate": 5e6, "eta_median": 0.9, "eta_min": 0.7}
CU = {"eta": [0.27, 0.68, 1.22], "k": [3.6, 2.6, 2.3]}
ANALYTIC = {
    "lambert": {"model": "lambert"},
    "ggx-0.03": {"model": "microfacet", "distribution": "ggx", "alpha": 0.03, **CU},
    "ggx-0.3": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, **CU},
    "cook-torrance-cu": {"model": "cook-torrance", "m": 0.2, "ior": "Cu", "rho": [0, 0, 0], "ks": 1},
}
THETAS = (0.0, 30.0, 60.0, 80.0)


def _direction(theta_deg, phi_deg=40.0):
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _eta(y):
    m2 = float(np.mean(y * y))
    return float(np.mean(y)) ** 2 / m2 if m2 > 0 else 0.0


def _materials(tmp, quick):
    from brdf import models
    from brdf import tabulate
    from brdf.tabulate.neural.nbrdf import MATERIALS

    names = list(ANALYTIC) + list(MATERIALS)
    if quick:
        names = ["lambert", "ggx-0.03", "chrome", "white-diffuse-bball"]
    for name in names:
        if name in ANALYTIC:
            src = models.from_spec(ANALYTIC[name])
            tab = tabulate.bake(src, error_pairs=0)
        else:
            src = models.from_spec({"model": "nbrdf", "material": name})
            path = Path(tmp) / f"{name}.binary"
            tabulate.bake(src, error_pairs=0).save(path)
            tab = tabulate.load(path)
        yield name, src, tab


@section("sampling", "Table sampling: efficiency, build, memory, sample / pdf throughput")
def run(ctx: Context) -> str:
    import numba

    from brdf.models import warps
    from brdf.tabulate import metrics
    from brdf.tabulate.sampling import sampler as sampling

    n_eta = 1 << (14 if ctx.quick else 17)
    pairs = 1 << (16 if ctx.quick else 20)
    rng = np.random.default_rng(ctx.seed)
    rows, builds, ratios = [], [], []
    etas_ok = True
    chrome = None
    with tempfile.TemporaryDirectory() as tmp:
        for name, src, tab in _materials(tmp, ctx.quick):
            sampling.build(tab, resolution=(2, 2, 2))  # compile once
            tab.interpolation_values()
            t0 = time.perf_counter()
            st = sampling.structure_for(tab)
            build_s = time.perf_counter() - t0
            builds.append(build_s)
            ratios.append(st.nbytes / tab.values.nbytes)
            eta, eta_cos = [], []
            for theta in THETAS:
                wo = np.broadcast_to(_direction(theta), (n_eta, 3))
                u = rng.random((n_eta, 3))
                eta.append(_eta(metrics.luminance(tab.sample(wo, u).weight)))
                wi = warps.sample_cosine_hemisphere(u[:, 1:])
                eta_cos.append(_eta(metrics.luminance(tab.eval(wi, wo)) * np.pi))
            etas_ok &= np.median(eta) >= TARGETS["eta_median"] and min(eta) >= TARGETS["eta_min"]
            err = metrics.projected_rmse(tab, src, n=pairs, seed=1)
            rows.append([name] + [f"{e:.3f} ({c:.4f})" for e, c in zip(eta, eta_cos)]
                        + [f"{np.median(eta):.3f}", f"{100 * err:.3f}", f"{build_s:.2f}"])
            if name == "chrome":
                chrome = tab
        if chrome is None:  # pragma: no cover - chrome is always measured
            raise RuntimeError("chrome missing")
        n = ctx.n
        z = rng.random(n)
        phi = 2 * np.pi * rng.random(n)
        r = np.sqrt(1.0 - z * z)
        wo = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        wi = np.stack([r * np.cos(phi + 1.0), r * np.sin(phi + 1.0), z[::-1]], axis=1)
        u = rng.random((n, 3))
        rates = {
            "sample": n / best_time(lambda: chrome.sample(wo, u), ctx.repeats),
            "pdf": n / best_time(lambda: chrome.pdf(wi, wo), ctx.repeats),
            "eval (the table's lookup, for reference)": n / best_time(lambda: chrome.eval(wi, wo), ctx.repeats),
        }
    res = sampling.structure_for(chrome).resolution
    out = [
        f"Structure: {res[0]} theta_o slices x {res[1]} v cells x {res[2]} phi cells, defensive "
        f"fraction {sampling.DEFENSIVE}. eta from {n_eta:,} samples per view (phi_o = 40 deg); in "
        f"brackets cosine sampling's eta on the same uniforms. E: the table's projected "
        f"relative RMSE against its source (analytic model, or the neural fit the MERL file was "
        f"made from), {pairs:,} pairs.",
        "",
        table(["material"] + [f"eta {t:g} deg (cosine)" for t in THETAS] + ["median eta", "E (%)", "build s"], rows),
        "",
        table(["operation", "M queries/s"], [[k, v / 1e6] for k, v in rates.items()]),
        "",
        f"{n:,} random queries, best of {ctx.repeats}, numba threads: {numba.get_num_threads()}.",
        "",
        "Targets:",
        f"- eta median >= 0.9 and min >= 0.7 over theta_o for every material: {'met' if etas_ok else 'NOT met'}",
        f"- build <= 2 s per material: max {max(builds):.2f} s, {'met' if max(builds) <= TARGETS['build_s'] else 'NOT met'}",
        f"- memory <= 2x the table's values: max {max(ratios):.2f}x, "
        f"{'met' if max(ratios) <= TARGETS['memory_ratio'] else 'NOT met'}",
        f"- sample >= 5 M/s: {rates['sample'] / 1e6:.2f} M/s, {'met' if rates['sample'] >= TARGETS['rate'] else 'NOT met'}",
        f"- pdf >= 5 M/s: {rates['pdf'] / 1e6:.2f} M/s, {'met' if rates['pdf'] >= TARGETS['rate'] else 'NOT met'}",
    ]
    return "\n".join(out)

"""Section ``anisotropic``: 4D (anisotropic) half-angle tables and RGL ``.bsdf`` files.

The limits of issue #20, measured beside a baseline in the same run: the 90x90x180 linear 3D
table's eval (the hot path every table shares). For anisotropic GGX copper (alpha_u 0.1,
alpha_v 0.4) at the default 4D shape (orthotropic): eval (linear lookup), pdf and sample of
the table's own sampler (built before timing; its build time reported), the bake (without
the stored error estimate); for the RGL file written from the same GGX at the writer's
default resolutions: the write, then eval, pdf and sample of the file read back. Rates in
million queries per second, best of ``repeats`` on ``n`` random pairs, all cores.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

from . import Context, section
from .report import table
from .timing import best_time

GGX = {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"}
ISO = {"model": "microfacet", "distribution": "ggx", "alpha": 0.2, "ior": "Cu"}
#: the issue's limits: M/s for rates, seconds for builds
TARGETS = {"4D eval": 5.0, "4D sample": 2.0, ".bsdf eval": 3.0, "4D bake s": 30.0, ".bsdf write s": 30.0}


def _pairs(rng, n):
    from brdf.models import warps

    wi = warps.sample_uniform_hemisphere(rng.random((n, 2)))
    wo = warps.sample_uniform_hemisphere(rng.random((n, 2)))
    return wi, wo, rng.random((n, 3))


def _rates(brdf, wi, wo, u, repeats):
    n = len(wi)
    return (n / best_time(lambda: brdf.eval(wi, wo), repeats) / 1e6,
            n / best_time(lambda: brdf.pdf(wi, wo), repeats) / 1e6,
            n / best_time(lambda: brdf.sample(wo, u), repeats) / 1e6)


def _verdict(name, value, smaller=False):
    target = TARGETS.get(name)
    if target is None:
        return "-"
    met = value <= target if smaller else value >= target
    return f"{'<=' if smaller else '>='} {target:g}: {'met' if met else 'missed'}"


@section("anisotropic", "Anisotropic 4D tables and RGL .bsdf files")
def run(ctx: Context) -> str:
    from brdf import models
    from brdf.tabulate.rgl import write as rgl_write
    from brdf.tabulate.rgl.model import RGLBRDF
    from brdf.tabulate.tables import bake as bake3, table4d

    rng = np.random.default_rng(ctx.seed)
    n = 1 << (16 if ctx.quick else 20)
    wi, wo, u = _pairs(rng, n)
    rows = []
    base = bake3.bake(ISO, error_pairs=0)
    b_eval = n / best_time(lambda: base.eval(wi, wo), ctx.repeats) / 1e6
    rows.append(["3D table 90x90x180, linear (baseline)", f"{b_eval:.3g}", "-", "-", "-", "-", "-"])

    t0 = time.perf_counter()
    t4 = table4d.bake(GGX, error_pairs=0)
    bake_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    t4.sampling()
    sampler_s = time.perf_counter() - t0
    e, p, s = _rates(t4, wi, wo, u, ctx.repeats)
    rows.append([f"4D table {'x'.join(map(str, t4.shape))} {t4.symmetry}, linear", f"{e:.3g}", f"{p:.3g}",
                 f"{s:.3g}", f"bake {bake_s:.2f} s, sampler {sampler_s:.2f} s", f"{e / b_eval:.2f}",
                 "; ".join([_verdict("4D eval", e), _verdict("4D sample", s), _verdict("4D bake s", bake_s, True)])])

    with tempfile.TemporaryDirectory(prefix="brdf-bench-rgl-") as folder:
        path = os.path.join(folder, "ggx.bsdf")
        t0 = time.perf_counter()
        rgl_write.write(models.from_spec(GGX), path)
        write_s = time.perf_counter() - t0
        r = RGLBRDF(path)
        e, p, s = _rates(r, wi, wo, u, ctx.repeats)
        size = os.path.getsize(path)
    rows.append([f"RGL .bsdf (writer's default grids, {size / 2**20:.1f} MiB)", f"{e:.3g}", f"{p:.3g}", f"{s:.3g}",
                 f"write {write_s:.2f} s", f"{e / b_eval:.2f}",
                 "; ".join([_verdict(".bsdf eval", e), _verdict(".bsdf write s", write_s, True)])])
    head = table(["representation", "eval M/s", "pdf M/s", "sample M/s", "build", "eval / baseline", "targets"], rows)
    return (f"{head}\n\nAnisotropic GGX copper (alpha_u 0.1, alpha_v 0.4); baseline: the linear 90x90x180 table "
            f"of isotropic GGX copper (alpha 0.2). Best of {ctx.repeats} on {n:,} uniform pairs, all cores.")


if __name__ == "__main__":
    print(run(Context(quick="--quick" in sys.argv)))

"""Section ``tradeoff``: the representation ladder (:mod:`brdf.tabulate.ladder`) on a fixed set.

Analytic: GGX copper at alpha 0.05 and 0.3, the catalog's Cook-Torrance copper
(``copper-cook-torrance``), Oren-Nayar clay (``clay-oren-nayar``) and a plastic (``plastic-red``).
Measured: seven of the real MERL materials (the catalog's ``merl-*``: chrome, red fabric, pink
felt, nickel, gold metallic paint, blue acrylic, white diffuse bball), each against its packaged
neural fit of the MERL measurement (the measurement this package ships).

For each material every rung of the default ladder is built and measured (rates, bytes, build
time, E, sampling efficiency, lit-sphere error); the section reports, per material, the fastest
representation within 1 % and within 0.1 % error, then the full tables. A full run writes the
figures to ``docs/tradeoff.json`` and the plots to ``docs/images/tradeoff-<material>.png`` and
``docs/images/tradeoff-<material>-spheres.png`` (atomically, all or none). ``--quick`` runs the
quick ladder on GGX copper 0.3 and MERL chrome and writes nothing. Rates over the service are
measured too when ``BRDF_BENCH_TRADEOFF_SERVICE=1``.

A full run is long: three neural fits per material (see docs/tradeoff.md for the split).
``python -m bench.tradeoff [--quick]`` runs this section alone.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from . import Context, section
from .report import table

CU = {"ior": "Cu"}
ANALYTIC = {
    "ggx-copper-0.05": {"model": "microfacet", "distribution": "ggx", "alpha": 0.05, **CU},
    "ggx-copper-0.3": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, **CU},
}
CATALOG = ("copper-cook-torrance", "clay-oren-nayar", "plastic-red", "merl-chrome", "merl-red-fabric",
           "merl-pink-felt", "merl-nickel", "merl-gold-metallic-paint", "merl-blue-acrylic",
           "merl-white-diffuse-bball")
QUICK = ("ggx-copper-0.3", "merl-chrome")
DOCS = Path(__file__).resolve().parents[1] / "docs"


def materials(quick: bool) -> list[tuple[str, dict]]:
    """(id, spec) of the fixed set (the catalog's specs from its built-in entries)."""
    from brdf.service.catalog.entries import builtin_entries

    catalog = {e["id"]: e["spec"] for e in builtin_entries()}
    out = list(ANALYTIC.items()) + [(i, catalog[i]) for i in CATALOG]
    return [m for m in out if m[0] in QUICK] if quick else out


@section("tradeoff", "Run time against error: the representation ladder")
def run(ctx: Context) -> str:
    import tempfile

    from brdf.service.rates import measure_service
    from brdf.tabulate import ladder

    ladder.register_service_rates(measure_service)
    service = os.environ.get("BRDF_BENCH_TRADEOFF_SERVICE", "") == "1"
    results = []
    for mid, spec in materials(ctx.quick):
        results.append(ladder.run_ladder(spec, material_id=mid, quick=ctx.quick, seed=ctx.seed, service=service,
                                         pairs=ladder.QUICK_PAIRS if ctx.quick else 1 << 20,
                                         progress=lambda text: print(f"tradeoff: {text}", file=sys.stderr,
                                                                     flush=True)))
    if ctx.quick:
        with tempfile.TemporaryDirectory() as tmp:  # the plots are drawn, not kept
            ladder.write_outputs(results, tmp)
        where = "quick run: no files written"
    else:
        ladder.write_outputs(results, DOCS, md_name=None, json_name="tradeoff.json",
                             image_dir=DOCS / "images")
        where = "figures in docs/tradeoff.json, plots in docs/images/tradeoff-*.png"
    def best(res, budget, built):
        r = ladder.fastest_within(res, budget, built_only=built)
        return f"{r.name} ({100 * r.error:.3g} %, {r.eval_rate / 1e6:.3g} M/s)" if r else "none"

    rows = [[res.material] + [best(res, b, built) for built in (False, True) for b in ladder.BUDGETS]
            + [f"{res.seconds['total']:.0f}"] for res in results]
    head = table(["material", "fastest within 1 % (E, eval rate)", "fastest within 0.1 %",
                  "fastest built within 1 %", "fastest built within 0.1 %", "ladder s"], rows)
    return (f"{head}\n\nReference: the exact model for analytic materials, the packaged neural fit of the "
            f"MERL measurement for `merl-*`. Built: the representations made from the material (tables, "
            f"fits), without the exact model or the reference itself. {where}.\n\n{ladder.markdown(results)}")


if __name__ == "__main__":
    print(run(Context(quick="--quick" in sys.argv)))

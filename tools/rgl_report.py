"""Round trip of RGL ``.bsdf`` files per material: write each catalog material with the
writer's default resolutions (``brdf.tabulate.rgl.write``), read it back
(``{"model": "rgl"}``) and measure its error E against the material (the project's
projected relative RMSE of luminance, ``brdf.tabulate.metrics``, 2^20 uniform pairs, seed 11)
beside the median relative error of the luminance over pairs with both polar angles below
75 degrees where the source's f is at least 1e-3 of its largest there (relative errors of
values near 0 say nothing).

``python tools/rgl_report.py [ID...]`` prints a markdown table (for docs/rgl-format.md).
For the ``merl-*`` materials the source is the packaged neural fit of the MERL measurement
(``{"model": "nbrdf"}``), as the ladder measures them.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

DEFAULT = ("white-lambert", "clay-oren-nayar", "plastic-red", "copper-phong", "copper-cook-torrance", "gold",
           "gold-rough", "chrome", "aluminium-brushed", "steel-brushed-ward", "satin-ashikhmin-shirley",
           "merl-red-fabric", "merl-gold-metallic-paint", "merl-nickel", "merl-chrome")
PAIRS = 1 << 20


def source_spec(mid: str) -> dict:
    from brdf.service.catalog.entries import builtin_entries

    if mid.startswith("merl-"):
        return {"model": "nbrdf", "material": mid[len("merl-"):]}
    return next(e["spec"] for e in builtin_entries() if e["id"] == mid)


def main(ids) -> int:
    from brdf import models
    from brdf.tabulate import metrics
    from brdf.tabulate.rgl import write

    rows = []
    wi, wo = metrics.random_pairs(1 << 16, seed=12)
    lit = (wi[:, 2] > np.cos(np.radians(75))) & (wo[:, 2] > np.cos(np.radians(75)))
    for mid in ids:
        src = models.from_spec(source_spec(mid))
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, f"{mid}.bsdf")
            t0 = time.perf_counter()
            try:
                written_e = write.write(src, path)
            except ValueError as e:  # the writer refuses what it cannot hold
                rows.append(f"| {mid} | {'yes' if src.isotropic else 'no'} | refused: {str(e).split(' (on')[0][len('rgl: the RGL parameterization holds this source with error '):]} | | | | {time.perf_counter() - t0:.1f} |")
                print(rows[-1], file=sys.stderr, flush=True)
                continue
            seconds = time.perf_counter() - t0
            size = os.path.getsize(path)
            rgl = models.from_spec({"model": "rgl", "path": path})
            e = metrics.projected_rmse(rgl, src, n=PAIRS, seed=11)
            f, g = rgl.eval(wi[lit], wo[lit]), src.eval(wi[lit], wo[lit])
        y, z = metrics.luminance(f), metrics.luminance(g)
        ok = z >= 1e-3 * z.max()
        med = float(np.median(np.abs(y[ok] - z[ok]) / z[ok]))
        rows.append(f"| {mid} | {'yes' if src.isotropic else 'no'} | {100 * e:.3g} % | {100 * written_e:.3g} % | "
                    f"{100 * med:.3g} % | {size / 2**20:.1f} MiB | {seconds:.1f} |")
        print(rows[-1], file=sys.stderr, flush=True)
    print("| material | isotropic | E | E the writer measured | median relative error | file | write s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or DEFAULT))

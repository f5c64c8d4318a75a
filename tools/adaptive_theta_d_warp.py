"""Would a theta_d warp pay off in adaptive tables? An experiment for docs/adaptive-tables.md.

Emulates a half-angle table whose theta_d bins are warped, theta_d = pi/2 (1 - (1 - u)^p)
(p = 1 is the linear axis; p > 1 puts bins towards grazing theta_d, where Fresnel rises),
with the existing linear-lookup kernel: the packed array holds c f and c at the warped bin
centres, and each query's theta_d is mapped to u before the kernel's linear index. It prints
E (tabulate.metrics, 2^19 pairs) for a few materials at the adaptive shape the report found
and at fewer theta_d bins. Nothing here is used by the library.

    python tools/adaptive_theta_d_warp.py
"""

from __future__ import annotations

import numpy as np

from brdf import models
from brdf.models.halfdiff import from_halfdiff, to_halfdiff
from brdf.tabulate import metrics
from brdf.tabulate.tables import lookup

#: (material, adaptive shape found by tools/adaptive_report.py, theta_h mapping)
CASES = [("alum-bronze", (148, 75, 24), "sqrt"), ("pink-felt", (75, 118, 75), "linear"),
         ("chrome", (118, 24, 8), "sqrt")]


def warped_E(b, shape, theta_h, p, wi, wo, ref_y, w):
    """E of the emulated table of ``b`` with warp exponent ``p`` on theta_d."""
    nh, nd, npd = shape
    u = (np.arange(nh) + .5) / nh
    th = (u*u if theta_h == "sqrt" else u) * np.pi/2
    ud = (np.arange(nd) + .5) / nd
    td = np.pi/2 * (1 - (1 - ud)**p)
    pd = (np.arange(npd) + .5) / npd * np.pi
    TH, TD, PD = np.meshgrid(th, td, pd, indexing="ij")
    ci, co = from_halfdiff(TH.ravel(), 0.0, TD.ravel(), PD.ravel())
    f = b.eval(ci, co)
    c = np.maximum(ci[:, 2], 0) * np.maximum(co[:, 2], 0)
    ok = (ci[:, 2] > 0) & (co[:, 2] > 0)
    c = np.where(ok, c, 0.0)
    packed = np.concatenate([f * c[:, None], c[:, None]], axis=1).reshape(nh, nd, npd, 4).astype(np.float32)
    qh, _, qd, qp = to_halfdiff(wi, wo)
    qu = 1 - (1 - np.clip(qd / (np.pi/2), 0.0, 1.0)) ** (1/p)
    v = lookup.interp_angles(qh, qu * np.pi/2, qp, packed, theta_h == "sqrt", 3)
    v = np.maximum(v, 0)
    y2 = metrics.luminance(v) * w
    return float(np.sqrt(np.sum((y2 - ref_y)**2) / np.sum(ref_y**2)))


def main() -> None:
    wi, wo = metrics.random_pairs(1 << 19, seed=11)
    w = wi[:, 2] * wo[:, 2]
    for mat, shape, th in CASES:
        b = models.from_spec({"model": "nbrdf", "material": mat})
        ref = metrics.luminance(b.eval(wi, wo)) * w
        for nd in sorted({shape[1], shape[1] // 2, max(8, shape[1] // 3)}):
            es = [warped_E(b, (shape[0], nd, shape[2]), th, p, wi, wo, ref, w) for p in (1.0, 1.5, 2.0)]
            print(mat, (shape[0], nd, shape[2]), th, "E at p = 1, 1.5, 2:", np.round(np.array(es) * 100, 3), "%",
                  flush=True)


if __name__ == "__main__":
    main()

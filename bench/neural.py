"""Section ``neural``: default neural fits (``tabulate.fit``) of 14 materials, and ONNX eval speed.

* Sources: the 12 real MERL materials as 90x90x180 tables baked from the shipped NBRDF fits
  (as ``brdf bake chrome`` makes them), and Cook-Torrance copper at m = 0.1 and 0.3 (the
  analytic model itself).
* Per material: parameters and ONNX file size, the time of the whole ``fit`` call (pairs,
  training, validation; wall and CPU), and E (:func:`brdf.tabulate.metrics.projected_rmse`) and
  the log error (:func:`brdf.tabulate.metrics.log_error`) of the ONNX file served by the
  ``neural`` model against the source on 2^20 random pairs (2^16 quick), beside the size
  and the same two errors of the 90x90x180 table (against the shipped fit for the MERL
  materials, against the model for copper).
* Speed: onnxruntime eval (2 threads, the session called directly on float32 arrays) of a
  default fit, beside the ``neural`` model's eval (with validation) and the table's eval.

``--quick`` fits two materials briefly (a smoke check; its errors say nothing about the
targets).
"""

from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from . import Context, section
from .report import table
from .timing import best_time

TARGETS = {"E": 0.05, "log_error": 0.02, "seconds": 180.0, "parameters": 1000, "eval": 5e6}
COPPER = {"model": "cook-torrance", "ks": 1.0, "rho": 0.0, "ior": "Cu"}


def sources(quick: bool):
    from brdf.tabulate.neural.nbrdf import MATERIALS

    out = [(m, {"model": "nbrdf", "material": m}) for m in MATERIALS]
    out += [(f"copper m={m}", {**COPPER, "m": [m]}) for m in (0.1, 0.3)]
    if quick:
        out = [out[3], out[-1]]  # chrome, copper m = 0.3
    return out


@section("neural", "Neural fits: size, training time, error, ONNX eval speed")
def run(ctx: Context) -> str:
    from brdf import models
    from brdf import tabulate
    from brdf.tabulate import metrics

    pairs = 1 << 16 if ctx.quick else 1 << 20
    kw = dict(epochs=3, samples=1 << 16) if ctx.quick else {}
    rows = []
    met = {"E": 0, "log_error": 0, "seconds": 0, "parameters": 0}
    speed_file = None
    tmp = tempfile.mkdtemp(prefix="neural-bench-")
    for name, spec in sources(ctx.quick):
        reference = models.from_spec(spec)
        tab = tabulate.bake(reference, error_pairs=0)
        # the fit's source: the table for the measured materials, the model for copper
        source = tab if spec["model"] == "nbrdf" else reference
        t0, c0 = time.perf_counter(), time.process_time()
        result = tabulate.fit(source, seed=0, progress=False, **kw)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        path = os.path.join(tmp, name.replace(" ", "_").replace("=", "") + ".onnx")
        result.save(path)
        net = models.from_spec({"model": "neural", "path": path, "threads": 2})
        e = metrics.projected_rmse(net, source, n=pairs, seed=11)
        le = metrics.log_error(net, source, n=pairs, seed=11)
        te = metrics.projected_rmse(tab, reference, n=pairs, seed=11)
        tle = metrics.log_error(tab, reference, n=pairs, seed=11)
        checks = {"E": e <= TARGETS["E"], "log_error": le <= TARGETS["log_error"],
                  "seconds": wall <= TARGETS["seconds"], "parameters": result.parameters <= TARGETS["parameters"]}
        for k, ok in checks.items():
            met[k] += ok
        rows.append([name, result.parameters, os.path.getsize(path) / 1024, f"{wall:.0f} / {cpu:.0f}",
                     f"{100 * e:.2f}", f"{le:.4f}", tab.values.nbytes / 2**20, f"{100 * te:.2f}", f"{tle:.4f}",
                     "yes" if all(checks.values()) else "NO"])
        if name == "chrome" or speed_file is None:
            speed_file, speed_table = path, tab
        print(f"  neural: {name}: E {100 * e:.2f} %, log {le:.4f}, {wall:.0f} s", flush=True)
    n_fit = len(rows)

    import onnxruntime as ort

    rng = np.random.default_rng(ctx.seed)
    n = ctx.n
    wi, wo = metrics.random_pairs(n, seed=int(rng.integers(1 << 31)))
    wi32, wo32 = wi.astype(np.float32), wo.astype(np.float32)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 2
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(speed_file, sess_options=opts, providers=["CPUExecutionProvider"])
    ort_rate = n / best_time(lambda: sess.run(["f"], {"wi": wi32, "wo": wo32}), ctx.repeats)
    chunk = 1 << 16

    def batched(s):
        for a in range(0, n, chunk):
            s.run(["f"], {"wi": wi32[a:a + chunk], "wo": wo32[a:a + chunk]})

    ort_batched = n / best_time(lambda: batched(sess), ctx.repeats)
    opts1 = ort.SessionOptions()
    opts1.intra_op_num_threads = 1
    opts1.inter_op_num_threads = 1
    sess1 = ort.InferenceSession(speed_file, sess_options=opts1, providers=["CPUExecutionProvider"])
    batched(sess1)
    cpu = []
    for _ in range(ctx.repeats):
        c0 = time.process_time()
        batched(sess1)
        cpu.append(time.process_time() - c0)
    cpu_rate = n / max(min(cpu), 1e-9)
    net = models.from_spec({"model": "neural", "path": speed_file, "threads": 2})
    model_rate = n / best_time(lambda: net.eval(wi, wo), ctx.repeats)
    speed_table.eval(wi[:64], wo[:64])
    table_rate = n / best_time(lambda: speed_table.eval(wi, wo), ctx.repeats)
    name = os.path.splitext(os.path.basename(speed_file))[0]
    out = [
        f"Default fits (`tabulate.fit(source, seed=0)`: hidden 21,21, "
        f"{'quick settings ' + str(kw) if kw else 'default epochs and samples'}), one torch thread; "
        f"errors of the ONNX file (onnxruntime) against the source on {pairs:,} uniform hemisphere pairs "
        "(seed 11). Time: the whole fit call (pairs, training, validation), wall / CPU seconds; "
        "the machine's load from other processes inflates wall time. Table: 90x90x180 float64 RGB, "
        "its errors against the shipped fit (MERL materials) or the model (copper).",
        "",
        table(["material", "parameters", "ONNX KiB", "fit s (wall / CPU)", "E %", "log error",
               "table MiB", "table E %", "table log error", "targets met"], rows),
        "",
        f"Eval of {name} ({n:,} random pairs, best of {ctx.repeats}):",
        "",
        table(["eval", "M queries/s"], [
            ["onnxruntime session, 2 threads, float32, one call", ort_rate / 1e6],
            [f"onnxruntime session, 2 threads, float32, calls of {chunk:,} rows", ort_batched / 1e6],
            [f"onnxruntime session, 1 thread, calls of {chunk:,} rows, per CPU second (less sensitive "
             "to load; x2 estimates 2 idle cores)", cpu_rate / 1e6],
            ["`neural` model eval (validation, float64 out)", model_rate / 1e6],
            ["90x90x180 table eval (linear, numba)", table_rate / 1e6],
        ]),
        "",
        "Targets:",
        f"- E <= 5 %: {met['E']} of {n_fit}",
        f"- log error <= 0.02: {met['log_error']} of {n_fit}",
        f"- fit <= 180 s wall: {met['seconds']} of {n_fit}",
        f"- <= 1000 parameters: {met['parameters']} of {n_fit}",
        f"- onnxruntime eval >= 5 M/s on 2 threads: {max(ort_rate, ort_batched) / 1e6:.1f} M/s, "
        f"{'met' if max(ort_rate, ort_batched) >= TARGETS['eval'] else 'NOT met'}",
    ]
    return "\n".join(out)

"""Full-size neural fits beyond the benchmark set: the default ``tabulate.fit`` of the 12
packaged MERL materials (90x90x180 tables baked from the shipped NBRDF fits) and of tables
baked from analytic models with randomly drawn parameters (tests/test_neural_robust.py's
``random_spec``, from a fixed generator so that the list is reproducible), and two sharp
analytic lobes (``HARD``).

    python tools/neural_robust_report.py OUT.jsonl [--random N] [--only NAME,...]

One JSON line per fit is appended to OUT.jsonl as soon as it is done (an interrupted run
keeps what it measured): E and the log error on 2^20 pairs of the reporting stream, the
selection error, wall and CPU seconds of the whole ``fit`` call, epochs trained, seconds per
epoch, the chosen restart and the load average when the fit ended.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


#: sharp analytic lobes on which a single start at 30 epochs missed 5 % (docs/neural.md)
HARD = {
    "ggx 0.02 eta/k": {"model": "sum", "terms": [
        {"model": "lambert", "albedo": [0.1, 0.1, 0.1]},
        {"model": "microfacet", "alpha": 0.02, "eta": [0.2, 0.4, 1.2], "k": [3.5, 2.6, 2.2], "distribution": "ggx"}]},
    "ggx Au 0.04": {"model": "sum", "terms": [
        {"model": "lambert", "albedo": [0.05, 0.08, 0.1]},
        {"model": "microfacet", "alpha": 0.04, "ior": "Au", "distribution": "ggx"}]},
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--random", type=int, default=4, help="random analytic tables")
    p.add_argument("--only", default="", help="comma-separated names to run")
    p.add_argument("--seed", type=int, default=2026, help="generator of the random tables")
    args = p.parse_args(argv)
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    from test_neural_robust import random_spec

    from brdf import tabulate
    from brdf.tabulate.neural.fit import fit
    from brdf.tabulate.neural.nbrdf import MATERIALS

    rng = np.random.default_rng(args.seed)
    jobs = [(f"random {i}", random_spec(rng)) for i in range(args.random)]
    jobs += [(m, {"model": "nbrdf", "material": m}) for m in MATERIALS]
    jobs += list(HARD.items())
    only = {s for s in args.only.split(",") if s}
    for name, spec in jobs:
        if only and name not in only:
            continue
        table = tabulate.bake(spec, error_pairs=0)
        t0, c0 = time.perf_counter(), time.process_time()
        r = fit(table, seed=0, progress=False, validation_pairs=1 << 20)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        epochs = r.settings["budget"]["epochs_trained"]
        row = {"name": name, "spec": spec, "E": r.validation["E"], "log_error": r.validation["log_error"],
               "selection_E": r.validation["selection_E"], "wall_s": wall, "cpu_s": cpu,
               "train_s": r.train_seconds, "epochs_trained": epochs, "s_per_epoch": r.train_seconds / max(1, epochs),
               "chosen": r.chosen, "kept_epoch": r.settings["kept_epoch"],
               "restarts_E": [x["selection_E"] for x in r.restarts], "load": os.getloadavg()[0]}
        with open(args.out, "a") as f:
            f.write(json.dumps(row) + "\n")
        print(f"{name}: E {100 * row['E']:.2f} %, log {row['log_error']:.4f}, {wall:.0f} s wall, "
              f"load {row['load']:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Section ``choose``: the error-budget chooser's own overhead once a choice is stored.

The issue's limit: <= 50 ms per material when the choice is cached. For each material of a
small fixed set the choice is made once (candidates: tables only, so that the first choice
costs seconds, not a fit), then timed again from the disk record (``forget_memory`` first:
a new process's first read) and from the in-memory record. The time is the chooser's alone:
reading and checking the stored choice, not building the chosen representation, which
:func:`brdf.tabulate.choose.resolve` does after it and which costs what its bake costs.
``python -m bench.choose`` runs this section alone.
"""

from __future__ import annotations

import sys
import tempfile
import time

from . import Context, section
from .report import table

MATERIALS = {
    "ggx-copper-0.3": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Cu"},
    "lambert": {"model": "lambert", "albedo": 0.5},
    "merl-chrome (packaged fit)": {"model": "nbrdf", "material": "chrome"},
}
BUDGET = 0.01
LIMIT_MS = 50.0


def _best_ms(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


@section("choose", "Error-budget chooser: overhead of a stored choice")
def run(ctx: Context) -> str:
    from brdf.tabulate import choose

    rows = []
    repeats = 3 if ctx.quick else 20
    with tempfile.TemporaryDirectory(prefix="brdf-bench-choose-") as folder:
        for name, source in MATERIALS.items():
            spec = {"model": "auto", "source": source, "max_error": BUDGET, "consider": ["table"],
                    "pairs": 1 << 14 if ctx.quick else 1 << 18}
            t0 = time.perf_counter()
            first = choose.choose(spec, cache_dir=folder)
            first_s = time.perf_counter() - t0

            def from_disk():
                choose.forget_memory()
                record = choose.choose(spec, cache_dir=folder)
                assert record.get("cached"), "the stored choice was not used"

            disk = _best_ms(from_disk, repeats)
            memory = _best_ms(lambda: choose.choose(spec, cache_dir=folder), repeats)
            worst = max(disk, memory)
            rows.append([name, first["chosen"]["spec"].get("model"), f"{first_s:.2f}", f"{disk:.2f}",
                         f"{memory:.3f}", "met" if worst <= LIMIT_MS else "missed"])
    head = table(["material", "chosen", "first choice s", "stored, from disk ms", "stored, in memory ms",
                  f"<= {LIMIT_MS:g} ms"], rows)
    return (f"{head}\n\nBudget E <= {100 * BUDGET:g} %, table candidates only; best of {repeats}. "
            f"The times are the chooser's (reading and checking the stored choice), not the build of the "
            f"chosen representation that follows it.")


if __name__ == "__main__":
    print(run(Context(quick="--quick" in sys.argv)))

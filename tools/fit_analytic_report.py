"""The E of 1- and 2-lobe analytic fits of the packaged MERL materials, for docs/analytic-fits.md.

    python tools/fit_analytic_report.py [--out results.json] [--lobes 1,2] [--pairs N] [--starts K]
                                        [MATERIAL_ID ...]

Each material (default: the 12 ``merl-*`` catalog ids) is resolved as ``brdf fit-analytic``
resolves a SOURCE, built once, and fitted by every model of
:data:`brdf.tabulate.fit_analytic.MODELS` at each lobe count; E is the fit's own
measurement (2^20 independent pairs). Results are appended to the JSON file as they come
(a rerun skips what it holds), and the markdown table is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from brdf import models
from brdf.tabulate.fit_analytic import ERROR_PAIRS, MODELS, fit_analytic
from brdf.service.cli import catalog_resolver
from brdf.tabulate import cli
from brdf.tabulate.ladder import resolve_sources

cli.register_resolver(catalog_resolver)  # catalog ids as SOURCE, as the `brdf` command takes them

MERL = ("alum-bronze", "black-obsidian", "blue-acrylic", "chrome", "gold-metallic-paint", "green-latex",
        "nickel", "pearl-paint", "pink-felt", "red-fabric", "two-layer-gold", "white-diffuse-bball")


def _save(path: str, rows: list) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(rows, f, indent=1)
    os.replace(tmp, path)


def table(rows: list, lobes: list[int]) -> str:
    by = {(r["material"], r["model"], r["lobes"]): r for r in rows}
    materials = list(dict.fromkeys(r["material"] for r in rows))
    head = "| material | " + " | ".join(f"{m} x{n}" for n in lobes for m in MODELS) + " |"
    lines = [head, "|" + "---|" * (1 + len(MODELS) * len(lobes))]
    for mat in materials:
        cells = []
        for n in lobes:
            for m in MODELS:
                r = by.get((mat, m, n))
                cells.append("" if r is None else f"{100 * r['error']:.1f}")
        lines.append(f"| {mat} | " + " | ".join(cells) + " |")
    secs = [r["seconds"] for r in rows]
    if secs:
        lines.append("")
        lines.append(f"E in %; {len(rows)} fits, {min(secs):.0f} to {max(secs):.0f} s each "
                     f"(median {sorted(secs)[len(secs) // 2]:.0f} s), plus the error measurement.")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("materials", nargs="*", default=[f"merl-{m}" for m in MERL])
    parser.add_argument("--out", default="analytic-fits.json")
    parser.add_argument("--lobes", default="1,2")
    parser.add_argument("--pairs", type=int, default=1 << 14)
    parser.add_argument("--starts", type=int, default=2)
    parser.add_argument("--error-pairs", dest="error_pairs", type=int, default=ERROR_PAIRS)
    args = parser.parse_args(argv)
    lobes = [int(x) for x in args.lobes.split(",")]
    rows = json.load(open(args.out, encoding="utf-8")) if os.path.exists(args.out) else []
    done = {(r["material"], r["model"], r["lobes"]) for r in rows}
    sources = {}
    for n in lobes:
        for mat in args.materials:
            for model in MODELS:
                if (mat, model, n) in done:
                    continue
                if mat not in sources:
                    sources[mat] = models.from_spec(resolve_sources([mat])[0][1])
                began = time.perf_counter()
                fit = fit_analytic(sources[mat], model, lobes=n, pairs=args.pairs, starts=args.starts,
                                   error_pairs=args.error_pairs)
                rows.append({"material": mat, "model": model, "lobes": n, "error": fit.error,
                             "fit_loss": fit.fit_loss, "seconds": fit.seconds,
                             "total_seconds": time.perf_counter() - began, "pairs": args.pairs,
                             "starts": args.starts, "spec": fit.spec})
                _save(args.out, rows)
                print(f"{mat} {model} x{n}: E = {100 * fit.error:.2f} % in {fit.seconds:.1f} s", file=sys.stderr)
    print(table(rows, lobes))
    return 0


if __name__ == "__main__":
    sys.exit(main())

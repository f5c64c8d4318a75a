"""Regenerate docs/adaptive-tables.md: the fixed MERL grid against adaptive tables.

For each real material of the catalog (ids ``merl-*``, whose sources are the packaged neural
fits of the MERL measurements), bake the fixed 90 x 90 x 180 sqrt grid, measure its error E
against the source, then search an adaptive table (:mod:`brdf.tabulate.tables.adaptive`)
with that E as its target, and compare the bytes. Both tables' E are also re-measured on one
common set of pairs independent of every set used to build or confirm either.

    python tools/adaptive_report.py [--materials ID,ID] [--out docs/adaptive-tables.md]
                                    [--json FILE]

Each material's figures are printed as they come, and the JSON (if asked) is rewritten after
each, so that a run stopped early keeps what it measured.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from brdf import models
from brdf.tabulate import metrics
from brdf.tabulate.tables.adaptive import adaptive_bake, table_bytes
from brdf.tabulate.tables.bake import bake
from brdf.tabulate.tables.table import MERL_SHAPE

CATALOG = os.path.join(os.path.dirname(__file__), "..", "brdf", "service", "data", "catalog.json")
PAIRS = 1 << 20
#: seeds: the MERL grid's E, and the common re-measurement (the adaptive search draws its own)
MERL_SEED, CHECK_SEED = 101, 202


def real_materials() -> list[tuple[str, dict]]:
    with open(CATALOG) as f:
        items = json.load(f)["materials"]
    return [(m["id"], m["spec"]["source"]) for m in items if m["id"].startswith("merl-")]


def measure(material_id: str, source: dict) -> dict:
    brdf = models.from_spec(source)
    t0 = time.perf_counter()
    merl = bake(brdf, shape=MERL_SHAPE, theta_h="sqrt", error_pairs=0)
    e_merl = metrics.projected_rmse(merl, brdf, n=PAIRS, seed=MERL_SEED)
    t1 = time.perf_counter()
    row = {"id": material_id, "merl_error": e_merl, "merl_bytes": table_bytes(MERL_SHAPE, merl.channels)}
    try:
        table = adaptive_bake(brdf, e_merl, pairs=PAIRS)
    except ValueError as e:
        row.update(adaptive_error=None, failure=str(e), search_s=time.perf_counter() - t1)
        return row
    r = table.adaptive
    row.update(
        shape=list(r.shape), theta_h=r.theta_h, adaptive_error=r.error, adaptive_bytes=r.bytes,
        ratio=row["merl_bytes"] / r.bytes, steps=len(r.history), bakes=r.bakes,
        merl_check=metrics.projected_rmse(merl, brdf, n=PAIRS, seed=CHECK_SEED),
        adaptive_check=metrics.projected_rmse(table, brdf, n=PAIRS, seed=CHECK_SEED),
        merl_s=t1 - t0, search_s=time.perf_counter() - t1)
    return row


def markdown(rows: list[dict], wanted: int) -> str:
    ok = [r for r in rows if r.get("adaptive_error") is not None]
    ten = sum(1 for r in ok if r["ratio"] >= 10)
    lines = [
        "| material | MERL grid E | adaptive shape | theta_h | adaptive E | bytes MERL / adaptive | ratio |"
        " E re-measured (MERL / adaptive) | search s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.get("adaptive_error") is None:
            lines.append(f"| {r['id']} | {100 * r['merl_error']:.3f} % | not reached: {r['failure']} "
                         f"| | | | | | {r['search_s']:.0f} |")
            continue
        nh, nd, npd = r["shape"]
        lines.append(
            f"| {r['id']} | {100 * r['merl_error']:.3f} % | {nh} x {nd} x {npd} | {r['theta_h']} "
            f"| {100 * r['adaptive_error']:.3f} % | {r['merl_bytes'] / 1e6:.2f} MB / "
            f"{r['adaptive_bytes'] / 1e6:.3f} MB | {r['ratio']:.1f}x "
            f"| {100 * r['merl_check']:.3f} % / {100 * r['adaptive_check']:.3f} % | {r['search_s']:.0f} |")
    lines.append("")
    lines.append(f"Ran {len(rows)} of {wanted} materials; 10x fewer bytes or better on {ten} of them.")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--materials", default=None, help="comma-separated catalog ids (default: every merl-*)")
    p.add_argument("--out", default=None, help="write the markdown table here (default: print it)")
    p.add_argument("--json", default=None, help="write every figure here")
    args = p.parse_args(argv)
    todo = real_materials()
    if args.materials:
        wanted = set(args.materials.split(","))
        todo = [m for m in todo if m[0] in wanted]
    rows = []
    for material_id, source in todo:
        rows.append(measure(material_id, source))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
        if args.json:
            tmp = args.json + ".tmp"
            with open(tmp, "w") as f:
                json.dump(rows, f, indent=1)
            os.replace(tmp, args.json)
    text = markdown(rows, len(real_materials()))
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, args.out)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

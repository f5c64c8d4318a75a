"""``brdf bake-rgl``: write sources as RGL ``.bsdf`` files (:mod:`brdf.tabulate.rgl.write`).

    brdf bake-rgl SOURCE... --out DIR [--rgb] [--force]

SOURCEs as for ``brdf bake`` (a ``.json`` material or list, a ``.binary`` / ``.exr`` table, a
material id). Each output is ``DIR/<id>_spec.bsdf`` (spectral: for Mitsuba 3's spectral
variants and pbrt-v4), or with ``--rgb`` ``DIR/<id>_rgb.bsdf`` (for Mitsuba's RGB variants),
the database's naming; written atomically, and skipped when a readable file is there unless
``--force``. A bad source does not stop the batch: each failure is reported in one line at
the end and the exit status is 1.
"""

from __future__ import annotations

import os
import sys


def add_command(sub) -> None:
    p = sub.add_parser("bake-rgl", help="write sources as RGL .bsdf files (Mitsuba 3 'measured', pbrt-v4)")
    p.add_argument("sources", nargs="+", metavar="SOURCE", help=".json material(s), .binary/.exr table, or material id")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--rgb", action="store_true", help="RGB files (field 'rgb' only) for Mitsuba's RGB variants")
    p.add_argument("--force", action="store_true", help="rewrite outputs that are readable already")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..cli import UsageError, expand_source
    from . import write
    from .model import read

    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise UsageError(f"--out: {args.out} is not a directory")
    os.makedirs(args.out, exist_ok=True)
    failures, made, kept = [], 0, 0
    for source in args.sources:
        try:
            jobs = expand_source(source)
        except ValueError as e:
            failures.append(f"{source}: {e}")
            continue
        for job in jobs:
            out = os.path.join(args.out, f"{job.id}_{'rgb' if args.rgb else 'spec'}.bsdf")
            if not args.force and os.path.isfile(out):
                try:
                    read(out)
                    kept += 1
                    continue
                except ValueError:
                    pass  # unreadable: made again
            spec = job.spec if job.spec is not None else {"model": "table", "path": job.path}
            try:
                write.write(spec, out, spectral=not args.rgb)
                made += 1
            except ValueError as e:
                failures.append(f"{job.id}: {e}")
    print(f"bake-rgl: {made} written, {kept} already complete, {len(failures)} failed", file=sys.stderr)
    for line in failures:
        print(f"  {line}", file=sys.stderr)
    return 1 if failures else 0

"""The ``brdf`` command line: table commands (bake, info, fit) live here.

``service.cli`` adds ``serve`` and is the console entry point. Errors in the user's
input exit with status 2 and a one-line message (:class:`UsageError`).

    brdf bake SOURCE... --out DIR [--format exr|merl] [--shape NH,ND,NP | NH,NPH,ND,NP]
              [--symmetry general|orthotropic] [--theta-h sqrt|linear] [--shard I/N] [--jobs N] [--force]
    brdf bake SOURCE... --out DIR --max-error E ...   (adaptive: the grid is searched)
    brdf bake SOURCE... --out DIR --format rgl        (RGL .bsdf files: the writer's own grid)
    brdf info FILE
    brdf fit SOURCE -o OUT.onnx [--hidden 21,21] [--epochs N] [--samples N] [--seed S]

A SOURCE is a ``.json`` file holding a material ``{"id": ..., "spec": {...}}`` or a list
of them, a ``.binary`` or ``.exr`` table file (id = its file stem), or a material id
looked up by the resolvers (:func:`register_resolver`; built in: the shipped neural fits
of real MERL materials, e.g. ``chrome``). Each output is ``DIR/<id>.exr``,
``DIR/<id>.binary`` or ``DIR/<id>.bsdf`` (:mod:`brdf.tabulate.rgl.command`), written
atomically (a temporary file renamed into place), so an interrupted batch leaves only
complete outputs; a rerun skips outputs that are already complete (readable, same grid)
unless ``--force``. A bad source does not stop the batch:
each failure is reported in one line at the end and the exit status is 1.
``--shard I/N`` bakes sources I, I+N, I+2N, ... (0 <= I < N) of the expanded list.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from typing import Callable

import numpy as np

EXTENSIONS = {"exr": ".exr", "merl": ".binary", "rgl": ".bsdf"}


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit status 2."""


# -- material ids ------------------------------------------------------------------------
Resolver = Callable[[str], "dict | None"]
_resolvers: list[Resolver] = []


def register_resolver(resolver: Resolver) -> None:
    """Add a lookup ``resolver(id) -> spec or None`` for SOURCE ids (e.g. the catalog).

    Resolvers registered later are asked first; the built-in one (the shipped neural
    MERL fits) last.
    """
    if resolver not in _resolvers:
        _resolvers.insert(0, resolver)


def builtin_resolver(material_id: str):
    from .neural.nbrdf import MATERIALS

    if material_id in MATERIALS:
        return {"model": "nbrdf", "material": material_id}
    return None


def resolve_id(material_id: str) -> dict:
    for r in _resolvers + [builtin_resolver]:
        spec = r(material_id)
        if spec is not None:
            return spec
    raise ValueError(f"unknown material id {material_id!r} (not a file and not in the catalog)")


# -- sources -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One output to make: ``id`` and either a ``spec`` or a table ``path``."""

    id: str
    spec: dict | None = None
    path: str | None = None


@dataclass(frozen=True)
class Failure:
    label: str
    message: str


def _check_id(material_id, where: str) -> str:
    if not isinstance(material_id, str) or not material_id or material_id.startswith(".") \
            or any(c in material_id for c in "/\\\0") or material_id != material_id.strip():
        raise ValueError(f"{where}: invalid material id {material_id!r} (a plain file name is needed)")
    return material_id


def expand_source(source: str) -> list[Job]:
    """The jobs one SOURCE stands for; raises ValueError for a bad source."""
    ext = os.path.splitext(source)[1].lower()
    if ext == ".json":
        try:
            with open(source, encoding="utf-8") as f:
                data = json.load(f)
        except OSError as e:
            raise ValueError(f"{source}: cannot read: {e.strerror or e}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"{source}: not valid JSON: {e}") from None
        items = data if isinstance(data, list) else [data]
        jobs = []
        for n, item in enumerate(items):
            where = f"{source}[{n}]" if isinstance(data, list) else source
            if not isinstance(item, dict) or "id" not in item or "spec" not in item:
                raise ValueError(f"{where}: expected a material {{\"id\": ..., \"spec\": {{...}}}}")
            if not isinstance(item["spec"], dict):
                raise ValueError(f"{where}: spec must be a JSON object")
            jobs.append(Job(_check_id(item["id"], where), spec=item["spec"]))
        return jobs
    if ext in (".binary", ".exr"):
        if not os.path.isfile(source):
            raise ValueError(f"{source}: no such file")
        stem = os.path.splitext(os.path.basename(source))[0]
        return [Job(_check_id(stem, source), path=source)]
    return [Job(_check_id(source, source), spec=resolve_id(source))]


def parse_shape(text: str) -> tuple[int, ...]:
    """NH,ND,NP (an isotropic table) or NH,NPH,ND,NP (an anisotropic 4D table)."""
    from .tables.table import check_shape
    from .tables.table4d import check_shape4

    try:
        dims = [int(x) for x in text.split(",")]
        return check_shape4(dims) if len(dims) == 4 else check_shape(dims)
    except ValueError:
        raise UsageError(f"--shape: expected three positive integers NH,ND,NP or four NH,NPH,ND,NP, "
                         f"got {text!r}") from None


def parse_max_error(text, shape, theta_h, fmt):
    """--max-error as a float in (0, 1), or None; not with --shape, --theta-h or MERL output."""
    if text is None:
        return None
    from .tables.adaptive import check_target

    for given, flag in ((shape, "--shape"), (theta_h, "--theta-h")):
        if given is not None:
            raise UsageError(f"--max-error: not with {flag} (the search chooses the grid)")
    if fmt == "merl":
        raise UsageError("--max-error: --format merl holds only 90,90,180 tables; use exr")
    try:
        return check_target(float(text), "--max-error")
    except ValueError as e:
        raise UsageError(f"--max-error: expected a number in (0, 1), got {text!r}" if "could not" in str(e)
                         else str(e)) from None


def parse_shard(text: str | None) -> tuple[int, int]:
    if text is None:
        return 0, 1
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise UsageError(f"--shard: expected I/N with 0 <= I < N, got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise UsageError(f"--shard: expected I/N with 0 <= I < N, got {text!r}")
    return i, n


# -- one output --------------------------------------------------------------------------
def output_path(out_dir: str, job: Job, fmt: str) -> str:
    return os.path.join(out_dir, job.id + EXTENSIONS[fmt])


def is_complete(path: str, fmt: str, shape, theta_h: str, max_error=None, symmetry=None) -> bool:
    """Whether ``path`` is already a readable output of the requested grid (or target)."""
    if not os.path.isfile(path):
        return False
    if fmt == "rgl":
        from .rgl.command import is_complete as rgl_is_complete

        return rgl_is_complete(path)
    try:
        if fmt == "exr":
            from .tables.exr import read_header

            info = read_header(path)
            if info.get("symmetry", symmetry) != symmetry:
                return False
            if max_error is not None:
                return (info.get("brdfErrorInfo") or {}).get("adaptive", {}).get("max_error") == max_error
            return info["shape"] == tuple(shape) and info["theta_h"] == theta_h
        from .tables.merl import HEADER_BYTES, _dims_from_header

        with open(path, "rb") as f:
            _dims_from_header(path, f.read(HEADER_BYTES), os.path.getsize(path))
        return True
    except ValueError:
        return False


def bake_job(job: Job, out_dir: str, fmt: str, shape, theta_h: str, max_error=None, symmetry=None) -> str:
    """Make one output atomically; returns its path."""
    from brdf import models

    if fmt == "rgl":
        from .rgl.command import bake as rgl_bake

        final = output_path(out_dir, job, fmt)
        rgl_bake(job, final)
        return final

    from .tables import exr, merl
    from .tables.bake import bake
    from .tables.io import load

    source = load(job.path) if job.path is not None else models.from_spec(job.spec)
    if max_error is not None:
        from .tables.adaptive import adaptive_bake

        table = adaptive_bake(source, max_error)
    elif len(shape) == 4:
        from .tables.table4d import bake as bake4d

        table = bake4d(source, shape=shape, symmetry=symmetry, theta_h=theta_h)
    else:
        table = bake(source, shape=shape, theta_h=theta_h)
    final = output_path(out_dir, job, fmt)
    tmp = os.path.join(out_dir, f".{job.id}.{os.getpid()}.tmp{EXTENSIONS[fmt]}")
    try:
        (exr if fmt == "exr" else merl).write(table, tmp)
        os.replace(tmp, final)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return final


def _run_job(args):
    job, out_dir, fmt, shape, theta_h, max_error, symmetry = args
    try:
        bake_job(job, out_dir, fmt, shape, theta_h, max_error, symmetry)
        return job.id, None
    except Exception as e:  # a bad source must not stop the batch
        return job.id, f"{type(e).__name__}: {e}" if not isinstance(e, ValueError) else str(e)


# -- commands ----------------------------------------------------------------------------
def run_bake(args) -> int:
    from tqdm import tqdm

    from .tables.table import MERL_SHAPE

    from .tables.table4d import DEFAULT_SHAPE, DEFAULT_SYMMETRY

    if args.format == "rgl":
        for flag, given in (("--shape", args.shape), ("--max-error", args.max_error),
                            ("--theta-h", args.theta_h), ("--symmetry", args.symmetry)):
            if given is not None:
                raise UsageError(f"--format rgl: not with {flag} (a .bsdf file has the RGL writer's own grid)")
    max_error = parse_max_error(args.max_error, args.shape, args.theta_h, args.format)
    if max_error is not None and args.symmetry is not None:
        raise UsageError("--max-error: not with --symmetry (an adaptive table is isotropic)")
    default = ",".join(map(str, DEFAULT_SHAPE)) if args.symmetry is not None else "90,90,180"
    shape = parse_shape(args.shape or default)
    if args.symmetry is not None and len(shape) != 4:
        raise UsageError("--symmetry: only with a 4D --shape NH,NPH,ND,NP (a 3D table is isotropic)")
    symmetry = (args.symmetry or DEFAULT_SYMMETRY) if len(shape) == 4 else None
    if symmetry is not None and args.format == "merl":
        raise UsageError("--format merl: MERL .binary holds only isotropic 90,90,180 tables; use exr")
    args.theta_h = args.theta_h or "sqrt"
    shard_i, shard_n = parse_shard(args.shard)
    if args.jobs < 1:
        raise UsageError(f"--jobs: expected a positive number, got {args.jobs}")
    if args.format == "merl" and (shape != MERL_SHAPE or args.theta_h != "sqrt"):
        raise UsageError("--format merl: MERL .binary holds only 90,90,180 tables with --theta-h sqrt")
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out: cannot create {args.out}: {e.strerror or e}") from None

    failures: list[Failure] = []
    jobs: list[Job] = []
    for source in args.sources:
        try:
            jobs.extend(expand_source(source))
        except ValueError as e:
            failures.append(Failure(source, str(e)))
    seen = {}
    for job in jobs:
        if job.id in seen:
            failures.append(Failure(job.id, "duplicate material id (one output per id); later one skipped"))
        else:
            seen[job.id] = job
    jobs = list(seen.values())[shard_i::shard_n]

    todo = [j for j in jobs if args.force or not is_complete(output_path(args.out, j, args.format),
                                                              args.format, shape, args.theta_h, max_error, symmetry)]
    skipped = len(jobs) - len(todo)
    work = [(j, args.out, args.format, shape, args.theta_h, max_error, symmetry) for j in todo]
    if symmetry is None and max_error is None and args.format != "rgl":
        _refuse_anisotropic(todo)  # a .bsdf file holds anisotropic sources
    bar = tqdm(total=len(work), desc="bake", unit="table", file=sys.stderr, disable=not work)
    made = 0
    try:
        if args.jobs == 1 or len(work) <= 1:
            results = (_run_job(w) for w in work)
            for material_id, err in results:
                if err:
                    failures.append(Failure(material_id, err))
                else:
                    made += 1
                bar.update(1)
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor, as_completed

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=args.jobs, mp_context=ctx) as pool:
                futures = [pool.submit(_run_job, w) for w in work]
                for fut in as_completed(futures):
                    material_id, err = fut.result()
                    if err:
                        failures.append(Failure(material_id, err))
                    else:
                        made += 1
                    bar.update(1)
    finally:
        bar.close()
    print(f"baked {made}, skipped {skipped} already complete, failed {len(failures)}", file=sys.stderr)
    for f in failures:
        print(f"brdf: failed: {f.label}: {f.message}", file=sys.stderr)
    return 1 if failures else 0


def _refuse_anisotropic(jobs: list[Job]) -> None:
    """``UsageError`` (exit 2, one line) when a spec source of a 3D bake is anisotropic: the
    bake would refuse it, and the way out is a 4D shape (or ``"average_phi_h"`` in a spec)."""
    from brdf import models

    for job in jobs:
        if job.spec is None or job.spec.get("model") in ("table", "auto"):
            continue  # a file, or a representation whose own bake checks its source
        try:
            anisotropic = not models.from_spec(job.spec).isotropic
        except ValueError:
            continue  # reported by its bake, with the other failures
        if anisotropic:
            raise UsageError(f"{job.id}: the source is anisotropic, which a 3D table cannot hold; "
                             f"bake a 4D table with --shape NH,NPH,ND,NP [--symmetry orthotropic|general]")


def _fmt(v) -> str:
    return " ".join(f"{x:.4g}" for x in np.atleast_1d(v))


def run_fit(args) -> int:
    """``brdf fit SOURCE -o OUT.onnx``: train a neural fit (:func:`brdf.tabulate.fit`) and write it."""
    from brdf import models

    from .neural.fit import describe, fit
    from .tables.io import load

    try:
        hidden = tuple(int(x) for x in args.hidden.split(","))
        if not hidden or min(hidden) < 1:
            raise ValueError
    except ValueError:
        raise UsageError(f"--hidden: expected positive layer widths like 21,21, got {args.hidden!r}") from None
    for name in ("epochs", "samples", "restarts"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name}: expected a positive number, got {getattr(args, name)}")
    if args.time_budget is not None and not args.time_budget > 0:
        raise UsageError(f"--time-budget: expected a positive number of seconds, got {args.time_budget}")
    if not args.out.lower().endswith(".onnx"):
        raise UsageError(f"-o/--out: expected a .onnx file name, got {args.out!r}")
    try:
        jobs = expand_source(args.source)
        if len(jobs) != 1:
            raise ValueError(f"{args.source}: holds {len(jobs)} materials; fit takes exactly one")
        job = jobs[0]
        source = job.path if job.path is not None else models.from_spec(job.spec)
        result = fit(source, hidden=hidden, epochs=args.epochs, samples=args.samples, seed=args.seed,
                     restarts=args.restarts, time_budget_s=args.time_budget)
    except ValueError as e:
        raise UsageError(str(e)) from None
    try:
        result.save(args.out)
    except OSError as e:
        raise UsageError(f"-o/--out: cannot write {args.out}: {e.strerror or e}") from None
    print(f"wrote {args.out}: {describe(result)}", file=sys.stderr)
    return 0


def run_info_onnx(path: str) -> int:
    from .neural.onnx_export import read_metadata

    try:
        meta = read_metadata(path)
    except ValueError as e:
        raise UsageError(str(e)) from None
    lines = [f"file: {path}", "format: ONNX neural fit (inputs wi, wo (N, 3) float32 -> f (N, C) 1/sr)"]
    lines += [f"{key}: {value}" for key, value in sorted(meta.items())]
    print("\n".join(lines))
    return 0


def run_info(args) -> int:
    from .tables import exr
    from .tables.io import load

    if args.file.lower().endswith(".onnx"):
        return run_info_onnx(args.file)
    try:
        table = load(args.file)
    except (OSError, ValueError) as e:
        raise UsageError(str(e)) from None
    axes = (f"theta_h {table.theta_h}, phi_h ({table.symmetry}), theta_d, phi_d" if len(table.shape) == 4
            else f"theta_h {table.theta_h}, theta_d, phi_d")
    names = exr.channel_names(table)
    measured = table.measured
    lines = [
        f"file: {args.file}",
        f"format: {'MERL .binary' if args.file.lower().endswith('.binary') else 'EXR table'}",
        f"shape: {' x '.join(map(str, table.shape))} ({axes})",
        f"channels: {', '.join(names)}",
        f"source: {table.source_json()}",
    ]
    if measured.any():
        v = table.values[measured]
        lines.append(f"values: {v.min():.4g} .. {v.max():.4g} 1/sr (measured bins)")
    else:
        lines.append("values: none measured")
    lines.append(f"not measured: {100.0 * (1.0 - measured.mean()):.2f} % of bin values")
    if table.error is not None:
        lines.append(f"bake error E: {100.0 * float(table.error['value']):.4f} %")
    lines.append("directional albedo (linear, cosine-sampled, 2^16 samples):")
    for deg in (0.0, 30.0, 60.0, 80.0):
        t = np.radians(deg)
        a = table.albedo(np.array([[np.sin(t), 0.0, np.cos(t)]]))[0]
        lines.append(f"  theta_o = {deg:4.0f} deg: {_fmt(a)}")
    print("\n".join(lines))
    return 0


def add_commands(sub: argparse._SubParsersAction, resolver: Resolver | None = None) -> None:
    """Register the tabulate subcommands (bake, info, fit) on ``sub``; ``resolver`` adds a
    material-id lookup (see :func:`register_resolver`)."""
    if resolver is not None:
        register_resolver(resolver)
    bake = sub.add_parser("bake", help="bake sources into half-angle tables (or RGL .bsdf files)")
    bake.add_argument("sources", nargs="+", metavar="SOURCE",
                      help=".json material(s), .binary/.exr table, or material id")
    bake.add_argument("--out", required=True, metavar="DIR", help="output directory")
    bake.add_argument("--format", choices=sorted(EXTENSIONS), default="exr")
    bake.add_argument("--shape", default=None, metavar="NH,ND,NP", help="grid (default 90,90,180)")
    bake.add_argument("--symmetry", choices=["general", "orthotropic"], default=None,
                      help="phi_h fold of a 4D table (default orthotropic; alone: the default 4D shape)")
    bake.add_argument("--theta-h", dest="theta_h", choices=["sqrt", "linear"], default=None,
                      help="theta_h mapping (default sqrt)")
    bake.add_argument("--max-error", dest="max_error", default=None, metavar="E",
                      help="adaptive: search the grid for error E in (0, 1) (not with --shape)")
    bake.add_argument("--shard", default=None, metavar="I/N", help="bake slice I of N (0-based)")
    bake.add_argument("--jobs", type=int, default=1, metavar="N", help="parallel processes")
    bake.add_argument("--force", action="store_true", help="remake outputs that are complete")
    bake.set_defaults(func=run_bake)
    info = sub.add_parser("info", help="describe a table file or an .onnx fit")
    info.add_argument("file", metavar="FILE")
    info.set_defaults(func=run_info)
    from .neural.fit import EPOCHS, RESTARTS, SAMPLES

    fit = sub.add_parser("fit", help="train a compact neural fit of a source, written as ONNX")
    fit.add_argument("source", metavar="SOURCE", help=".json material, .binary/.exr table, or material id")
    fit.add_argument("-o", "--out", required=True, metavar="OUT.onnx", help="output file")
    fit.add_argument("--hidden", default="21,21", metavar="W1,W2", help="hidden layer widths")
    fit.add_argument("--epochs", type=int, default=EPOCHS, metavar="N")
    fit.add_argument("--samples", type=int, default=SAMPLES, metavar="N", help="training pairs")
    fit.add_argument("--seed", type=int, default=0, metavar="S")
    fit.add_argument("--restarts", type=int, default=RESTARTS, metavar="N",
                     help="initial weights tried, the best by selection error continues")
    fit.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                     help="cap on training time; the best weights so far are kept (recorded)")
    fit.set_defaults(func=run_fit)
    from .render import add_command as add_render_command

    add_render_command(sub)
    from .ladder import add_command as add_tradeoff

    add_tradeoff(sub)
    from .stress import add_command as add_stress

    add_stress(sub)
    from .fit_analytic import add_command as add_fit_analytic

    add_fit_analytic(sub)
    from .choose import add_command as add_choose

    add_choose(sub)

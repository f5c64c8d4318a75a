"""The representation ladder: one material in every representation, each measured for speed
and error, so that a user can see what accuracy a faster representation costs.

>>> from brdf.tabulate import ladder
>>> result = ladder.run_ladder({"model": "microfacet", "distribution": "ggx", "alpha": 0.3})
>>> ladder.fastest_within(result, 0.01).name        # the fastest rung within E <= 1 %

A **rung** (:class:`Rung`) is one representation: its name, its kind and a function that builds
it (a BRDF behind the one interface) from the material's reference. :func:`default_rungs` lists
the ladder of a material:

* ``exact`` -- the analytic model itself (analytic sources only), or ``reference`` -- the measured
  data itself (measured sources);
* ``table-NHxNDxNP-nearest|linear`` -- half-angle tables (:mod:`brdf.tabulate.tables`) baked from
  the reference at :data:`TABLE_SHAPES`, read with either lookup (one bake per shape);
* ``neural-W1xW2`` -- neural fits (:func:`brdf.tabulate.neural.fit.fit`, Sztrajman et al. 2021) of
  the sizes in :data:`NEURAL_SIZES` (:data:`NEURAL_EPOCHS` epochs on the default fit's training
  pairs, each capped at :data:`NEURAL_TIME_BUDGET_S` of training), written as ONNX and run as the
  ``neural`` model;
* ``adaptive-E`` -- adaptive tables for the targets :data:`ADAPTIVE_TARGETS`
  (``brdf.tabulate.tables.adaptive``; the finer searched to :data:`ADAPTIVE_MAX_BINS` bins per
  axis); a target the search cannot reach makes the rung skipped, with the search's message;
* ``analytic-MODEL`` -- analytic models fitted to a measured material (Ngan, Durand & Matusik
  2005, "Experimental Analysis of BRDF Models"; ``brdf.tabulate.fit_analytic``), where present.

A rung whose module is not installed is kept in the list with ``skip`` set to the reason, and
reported as skipped.

The **reference** (what E is measured against): for an analytic source, the exact model; for a
measured material, the measured data itself: a table file (MERL ``.binary`` or ``.exr``) read
with its linear lookup, or, for the packaged MERL materials (``nbrdf`` specs, and the catalog's
``merl-*`` tables baked from them), the packaged neural fit of the MERL measurement, which is the
measurement this package ships (so the catalog's own 90x90x180 table of it is one of the rungs).

**Figures** (:func:`run_ladder`, one :class:`RungResult` per rung):

* eval, pdf and sample rates in this process, million queries per second, best of several
  repeats on ``rate_pairs`` random pairs (the timer is an argument, :func:`best_time` by default);
* optionally the same over the HTTP service (``service=True``): a ``brdf serve`` subprocess on a
  free loopback port whose catalog holds every rung (tables and fits by their saved files),
  queried in binary with :mod:`brdf_client` in 65,536-pair requests, 2 in flight (measured by
  :mod:`brdf.service.rates`, which the ``brdf`` command registers: this layer does not import
  the service);
* bytes in memory (the arrays the representation holds once eval, pdf and sample have been used:
  values, lookup array, sampling structures, weights) and on disk (the rung saved in its own
  format: EXR for tables, ONNX for neural fits, the spec's JSON for analytic models);
* build seconds (bake, fit, adaptive search; a bake shared by two lookups is counted for each);
* E, the project's error (:func:`brdf.tabulate.metrics.projected_rmse`) against the reference on
  ``pairs`` pairs drawn with a seed (:data:`ERROR_SEED` + ``seed``) independent of every seed used
  to build a rung;
* sampling efficiency eta = E[w]^2 / E[w^2] of the luminance of the sample weight
  w = f cos theta_i / pdf at theta_o = 0, 30, 60, 80 degrees (as in ``bench/sampling.py``; 1 is a
  perfect importance sampler);
* image error: :func:`brdf.tabulate.render.image_error` of the rung's lit sphere
  (:func:`brdf.tabulate.render.lit_sphere`) against the reference's, where that module is present.

:func:`pareto_front` picks the rungs that no other rung beats in both time per query and E;
:func:`fastest_within` answers "fastest within this error". ``brdf tradeoff`` (:func:`add_command`)
runs the ladder on the command line and writes a markdown table, a JSON file of every figure and,
per material, two PNG plots (matplotlib, the ``plot`` extra), every file atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from brdf import models
from brdf.models.base import BRDF

from . import metrics

#: table grids of the ladder (n_theta_h, n_theta_d, n_phi_d), coarse to MERL's own
TABLE_SHAPES = ((16, 16, 32), (32, 32, 64), (45, 45, 90), (90, 90, 180))
#: the lookups each table grid is read with
TABLE_LOOKUPS = ("nearest", "linear")
#: hidden layer widths of the neural rungs
NEURAL_SIZES = ((8, 8), (21, 21), (64, 64))
#: epochs of the neural rungs: half of the default fit's (:data:`brdf.tabulate.neural.fit.EPOCHS`),
#: so that three fits keep a material's ladder within the issue's 10 minutes on 2 cores
NEURAL_EPOCHS = 40
#: wall-clock cap of each neural rung's training (:func:`brdf.tabulate.neural.fit.fit`'s
#: ``time_budget_s``): three fits stay within 6 of the ladder's 10 minutes on a loaded machine;
#: a fit that hits it keeps its best epoch so far (``info["budget"]`` of the rung says so)
NEURAL_TIME_BUDGET_S = 120.0
#: error targets of the adaptive-table rungs
ADAPTIVE_TARGETS = (0.01, 0.001)
#: bins per axis the ladder's adaptive search may reach for targets below 1 % (256, the search's
#: own limit, at 1 % and above): a fine target grows every axis, and a search among bakes of up
#: to 256^3 bins of a slow reference (the packaged fits evaluate about 0.5 M pairs/s on 2 cores)
#: ran for more than 5 minutes on MERL chrome, longer than a whole ladder may take
ADAPTIVE_MAX_BINS = 128
#: (model, lobes) of the analytic-fit rungs of measured materials
ANALYTIC_FITS = (("microfacet", 1), ("cook-torrance", 2))
#: outgoing polar angles (degrees) of the sampling efficiency; phi_o = 40 degrees
THETAS = (0.0, 30.0, 60.0, 80.0)
PHI_O = 40.0
#: added to the run's seed for the error pairs, so that they are independent of the pairs any
#: rung was built from (fits use ``seed`` and their own validation seed 1; bakes use none)
ERROR_SEED = 104_729
#: the error budgets of the headline: the fastest representation within each
BUDGETS = (0.01, 0.001)
#: models whose spec is measured data rather than an analytic formula
MEASURED_MODELS = ("table", "nbrdf", "neural")
#: error pairs of a quick run (a smoke run; stated errors use >= 2^20)
QUICK_PAIRS = 1 << 16
KINDS = ("exact", "reference", "table", "neural", "adaptive", "analytic-fit")


# -- timing ---------------------------------------------------------------------------------
def best_time(fn, repeats: int = 3, warmup: int = 1) -> float:
    """Smallest wall time in seconds of ``fn()`` over ``repeats`` runs after ``warmup`` runs
    (the run least disturbed by other load)."""
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


# -- materials ------------------------------------------------------------------------------
@dataclass
class Material:
    """A material to run the ladder on: its ``id``, the ``spec`` it was given (None for a file),
    its ``reference`` BRDF and the spec of that reference (``reference_spec``; None for a file),
    whether it is ``measured``, and a sentence saying what the reference is."""

    id: str
    spec: dict | None
    reference: BRDF
    reference_spec: dict | None
    measured: bool
    note: str
    path: str | None = None


def material(source, material_id: str | None = None) -> Material:
    """The :class:`Material` of a spec (dict), a table file path (``.binary`` / ``.exr``) or a
    BRDF; see the module notes for what its reference is. ``ValueError`` for a bad source."""
    from .tables.io import load

    if isinstance(source, BRDF):
        spec = source.spec
        measured = spec is None or spec.get("model") in MEASURED_MODELS
        return Material(material_id or type(source).__name__, spec, source, spec, measured,
                        "the BRDF given" + (" (measured data)" if measured else " (the exact model)"))
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        try:
            table = load(path)
        except FileNotFoundError:
            raise ValueError(f"{path}: no such file") from None
        stem = os.path.splitext(os.path.basename(path))[0]
        return Material(material_id or stem, None, table, None, True,
                        f"the measured table {os.path.basename(path)} (linear lookup)", path=path)
    if not isinstance(source, dict):
        raise ValueError(f"expected a spec, a table file or a BRDF, got {type(source).__name__}")
    spec = models.registry.parse_spec(source)
    ref_spec = spec
    # a table baked from a spec is represented by its source: the ladder bakes its own tables
    while ref_spec.get("model") == "table" and isinstance(ref_spec.get("source"), dict):
        ref_spec = models.registry.parse_spec(ref_spec["source"])
    reference = models.from_spec(ref_spec)
    model = ref_spec.get("model")
    if model == "nbrdf":
        note = (f"the packaged neural fit of the MERL measurement of {ref_spec.get('material')!r}: the "
                f"measurement this package ships")
    elif model in MEASURED_MODELS:
        note = f"the measured data ({model})"
    else:
        note = f"the exact {model} model"
    return Material(material_id or str(model), spec, reference, ref_spec, model in MEASURED_MODELS, note,
                    path=ref_spec.get("path") if model == "table" else None)


# -- rungs ----------------------------------------------------------------------------------
@dataclass
class BuildContext:
    """What a rung's build function gets: the material, a folder for its files (removed after
    the run), the run's seed, a cache shared by the rungs of one run (one bake per grid), and
    where the built rung's file and service spec are recorded (``file``, ``service_spec``)."""

    material: Material
    workdir: str
    seed: int = 0
    quick: bool = False
    cache: dict = field(default_factory=dict)
    file: str | None = None
    service_spec: dict | None = None
    build_s: float = 0.0
    spec: dict | None = None
    info: dict | None = None


class RungUnavailable(Exception):
    """Raised by a rung's build when this material cannot have it (an error target the
    adaptive search cannot reach, say): the rung is reported as skipped with the message, and
    the ladder goes on. Any other exception stops the run."""


@dataclass(frozen=True)
class Rung:
    """One representation: ``name`` (unique in a ladder), ``kind`` (one of :data:`KINDS`),
    ``build(ctx) -> BRDF`` and the ``params`` it builds with; ``skip``: why it cannot be built
    here (None: it can)."""

    name: str
    kind: str
    build: Callable[[BuildContext], BRDF]
    params: dict = field(default_factory=dict)
    skip: str | None = None


def _spec_file(ctx: BuildContext, name: str, spec: dict) -> None:
    path = os.path.join(ctx.workdir, f"{name}.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump(spec, f, sort_keys=True)
    ctx.file, ctx.service_spec, ctx.spec = path, spec, spec


def _build_exact(ctx: BuildContext) -> BRDF:
    t0 = time.perf_counter()
    brdf = models.from_spec(ctx.material.reference_spec)
    ctx.build_s = time.perf_counter() - t0
    _spec_file(ctx, "exact", brdf.spec)
    return brdf


def _build_reference(ctx: BuildContext) -> BRDF:
    m = ctx.material
    if m.path is not None:
        ctx.file, ctx.service_spec = m.path, {"model": "table", "path": os.path.abspath(m.path)}
    elif m.reference_spec is not None:
        _spec_file(ctx, "reference", m.reference_spec)
        if m.reference_spec.get("model") == "nbrdf":  # its weights are package data: their file
            from importlib import resources

            ref = resources.files(__package__) / "data" / "nbrdf" / f"{m.reference_spec['material']}.npz"
            if ref.is_file():
                with resources.as_file(ref) as path:
                    ctx.file = os.fspath(path)
    ctx.spec = m.reference_spec or ({"model": "table", "path": m.path} if m.path else None)
    return m.reference


def _bake(ctx: BuildContext, shape):
    """The run's bake of the reference on ``shape`` (made once, saved as EXR once)."""
    from .tables.bake import bake

    key = ("bake", tuple(shape))
    if key not in ctx.cache:
        t0 = time.perf_counter()
        table = bake(ctx.material.reference, shape=shape, error_pairs=0)
        seconds = time.perf_counter() - t0
        path = os.path.join(ctx.workdir, "table-{}x{}x{}.exr".format(*shape))
        table.save(path)
        ctx.cache[key] = (table, seconds, path)
    return ctx.cache[key]


def _build_table(ctx: BuildContext, shape, interpolation: str) -> BRDF:
    table, seconds, path = _bake(ctx, shape)
    ctx.build_s, ctx.file = seconds, path
    ctx.service_spec = {"model": "table", "path": os.path.abspath(path), "interpolation": interpolation}
    ref = ctx.material.reference_spec
    ctx.spec = ({"model": "table", "source": ref, "shape": list(shape), "interpolation": interpolation}
                if ref is not None else ctx.service_spec)
    return table.with_interpolation(interpolation)


def _neural_settings(quick: bool) -> dict:
    from .neural.fit import SAMPLES

    return {"epochs": 3, "samples": 1 << 15} if quick else {"epochs": NEURAL_EPOCHS, "samples": SAMPLES}


def _build_neural(ctx: BuildContext, hidden, epochs=None, samples=None) -> BRDF:
    from .neural.fit import fit
    from .neural.onnx_model import NeuralBRDF

    settings = _neural_settings(ctx.quick)
    epochs = settings["epochs"] if epochs is None else epochs
    samples = settings["samples"] if samples is None else samples
    threads = max(1, min(os.cpu_count() or 1, 64))
    t0 = time.perf_counter()
    budget = None if ctx.quick else NEURAL_TIME_BUDGET_S
    result = fit(ctx.material.reference, hidden=hidden, epochs=epochs, samples=samples, seed=ctx.seed,
                 threads=threads, progress=False, validation_pairs=0,
                 **({"time_budget_s": budget} if budget else {}))
    ctx.build_s = time.perf_counter() - t0
    settings = result.settings if isinstance(result.settings, dict) else {}
    ctx.info = {k: settings[k] for k in ("restarts", "chosen_restart", "kept_epoch", "budget") if k in settings}
    path = os.path.join(ctx.workdir, "neural-{}.onnx".format("x".join(map(str, hidden))))
    result.save(path)
    brdf = NeuralBRDF(path, threads=threads)
    ctx.file = path
    ctx.service_spec = ctx.spec = {"model": "neural", "path": os.path.abspath(path), "threads": threads}
    brdf.spec = ctx.spec
    return brdf


def _build_adaptive(ctx: BuildContext, max_error: float) -> BRDF:
    from .tables.adaptive import adaptive_bake

    sizes = {"pairs": 1 << 16, "search_pairs": 1 << 14} if ctx.quick else {}
    t0 = time.perf_counter()
    try:
        table = adaptive_bake(ctx.material.reference, max_error, seed=ctx.seed,
                              max_bins=256 if max_error >= 0.01 else ADAPTIVE_MAX_BINS, **sizes)
    except ValueError as e:  # a target the search cannot reach (the message says how close it got)
        raise RungUnavailable(str(e)) from None
    ctx.build_s = time.perf_counter() - t0
    path = os.path.join(ctx.workdir, f"adaptive-{max_error:g}.exr")
    table.save(path)
    ctx.file = path
    ctx.service_spec = {"model": "table", "path": os.path.abspath(path)}
    ref = ctx.material.reference_spec
    ctx.spec = ({"model": "table", "source": ref, "max_error": max_error} if ref is not None
                else ctx.service_spec)
    return table


def _build_analytic_fit(ctx: BuildContext, model: str, lobes: int) -> BRDF:
    from .fit_analytic import fit_analytic

    # the fit's own stated E is not the ladder's (measured on the ladder's pairs): few pairs for it
    sizes = {"pairs": 1 << 13, "starts": 2, "error_pairs": 1 << 12} if ctx.quick else {"error_pairs": 1 << 14}
    t0 = time.perf_counter()
    result = fit_analytic(ctx.material.reference, model, lobes=lobes, seed=ctx.seed, **sizes)
    ctx.build_s = time.perf_counter() - t0
    _spec_file(ctx, f"analytic-{model}-{lobes}", result.spec)
    return models.from_spec(result.spec)


def _missing(module: str) -> str | None:
    """None where ``brdf.tabulate.<module>`` can be imported, else the reason it cannot."""
    import importlib

    try:
        importlib.import_module(f"{__package__}.{module}")
    except ImportError as e:
        return f"brdf.tabulate.{module} is not available ({e})"
    return None


def default_rungs(source_spec=None, measured: bool | None = None, quick: bool = False) -> list[Rung]:
    """The ladder of a material whose spec is ``source_spec`` (None: a table file, measured).

    ``measured`` overrides what the spec says (see :func:`material`); ``quick`` keeps the three
    coarser table grids, one small neural fit of few epochs, one adaptive target and one
    analytic fit on fewer pairs (a smoke run).
    """
    if measured is None:
        measured = True
        if isinstance(source_spec, dict):
            spec = source_spec
            while spec.get("model") == "table" and isinstance(spec.get("source"), dict):
                spec = spec["source"]
            measured = spec.get("model") in MEASURED_MODELS
    rungs = [Rung("reference", "reference", _build_reference) if measured else Rung("exact", "exact", _build_exact)]
    for shape in (TABLE_SHAPES[:3] if quick else TABLE_SHAPES):
        for lookup in TABLE_LOOKUPS:
            rungs.append(Rung("table-{}x{}x{}-{}".format(*shape, lookup), "table",
                              lambda ctx, s=shape, i=lookup: _build_table(ctx, s, i),
                              {"shape": list(shape), "interpolation": lookup}))
    torch_missing = None
    try:
        import importlib.util

        if importlib.util.find_spec("torch") is None:
            torch_missing = "torch (the train extra) is not installed"
    except (ImportError, ValueError):
        torch_missing = "torch (the train extra) is not installed"
    for hidden in (NEURAL_SIZES[:1] if quick else NEURAL_SIZES):
        rungs.append(Rung("neural-" + "x".join(map(str, hidden)), "neural",
                          lambda ctx, h=hidden: _build_neural(ctx, h),
                          {"hidden": list(hidden), **_neural_settings(quick)}, torch_missing))
    why = _missing("tables.adaptive")
    for target in ADAPTIVE_TARGETS[:1] if quick else ADAPTIVE_TARGETS:
        rungs.append(Rung(f"adaptive-{100 * target:g}%", "adaptive",
                          lambda ctx, t=target: _build_adaptive(ctx, t), {"max_error": target}, why))
    if measured:
        why = _missing("fit_analytic")
        for model, lobes in ANALYTIC_FITS[:1] if quick else ANALYTIC_FITS:
            rungs.append(Rung(f"analytic-{model}" + (f"-{lobes}" if lobes > 1 else ""), "analytic-fit",
                              lambda ctx, m=model, n=lobes: _build_analytic_fit(ctx, m, n),
                              {"model": model, "lobes": lobes}, why))
    return rungs


def select_rungs(rungs: list[Rung], names) -> list[Rung]:
    """The rungs named (by name or kind) in ``names``, in ladder order; ``ValueError`` for a
    name that is neither."""
    if not names:
        return list(rungs)
    known = {r.name for r in rungs} | {r.kind for r in rungs}
    bad = [n for n in names if n not in known]
    if bad:
        raise ValueError(f"unknown rung {bad[0]!r} (rungs: {', '.join(r.name for r in rungs)}; "
                         f"kinds: {', '.join(dict.fromkeys(r.kind for r in rungs))})")
    wanted = set(names)
    return [r for r in rungs if r.name in wanted or r.kind in wanted]


# -- measurements ---------------------------------------------------------------------------
@dataclass
class RungResult:
    """Every figure of one rung (None where not measured; ``skipped``: why it was not built)."""

    name: str
    kind: str
    params: dict
    spec: dict | None = None
    skipped: str | None = None
    build_s: float | None = None
    eval_rate: float | None = None      # queries per second, in-process
    pdf_rate: float | None = None
    sample_rate: float | None = None
    service: dict | None = None         # {"eval": q/s, "pdf": q/s, "sample": q/s} over HTTP
    memory_bytes: int | None = None
    disk_bytes: int | None = None
    error: float | None = None          # E against the reference
    image_error: float | None = None    # relative RMSE of the lit sphere against the reference's
    eta: dict | None = None             # theta_o (deg, as text) -> eta
    measure_s: float | None = None
    info: dict | None = None            # what the build reports of itself (a fit's restarts, budget)

    @property
    def ns_per_query(self) -> float | None:
        return 1e9 / self.eval_rate if self.eval_rate else None


@dataclass
class LadderResult:
    """A material's ladder: its id, what the reference is, the settings and every rung."""

    material: str
    reference: str
    measured: bool
    settings: dict
    rungs: list[RungResult]
    seconds: dict
    images: dict | None = None  # name -> (H, W, C) float32 lit sphere, "reference" first; not in JSON

    def to_json(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "images"}
        out["pareto"] = [self.rungs[i].name for i in pareto_front(self)]
        out["pareto_built"] = [self.rungs[i].name for i in pareto_front(self, built_only=True)]
        for key, built in (("fastest_within", False), ("fastest_built_within", True)):
            out[key] = {}
            for budget in BUDGETS:
                r = fastest_within(self, budget, built)
                out[key][f"{budget:g}"] = r.name if r else None
        return out


def memory_bytes(brdf) -> int:
    """Bytes of the arrays ``brdf`` holds: a table's values, its lookup array (linear) and the
    sampling structure of its lookup; a neural fit's weights (its ONNX file's size: onnxruntime
    holds them) and the table it samples with; for other BRDFs every numpy array reachable
    through their attributes. Each array is counted once."""
    from .neural.onnx_model import NeuralBRDF
    from .tables.table import HalfAngleTable

    seen: set[int] = set()

    def array(a) -> int:
        if id(a) in seen:
            return 0
        seen.add(id(a))
        return int(a.nbytes)

    def walk(obj, depth: int) -> int:
        if depth > 4 or id(obj) in seen:
            return 0
        if isinstance(obj, np.ndarray):
            return array(obj)
        seen.add(id(obj))
        if isinstance(obj, HalfAngleTable):
            total = array(obj.values)
            if obj.interpolation == "linear" and obj._lin is not None:
                total += array(obj._lin)
            s = obj.__dict__.get("_sampling", {}).get(obj.interpolation)
            return total + (0 if s is None or id(s) in seen else (seen.add(id(s)) or int(s.nbytes)))
        if isinstance(obj, NeuralBRDF):
            return (_file_bytes(obj.path) or 0) + (walk(obj._table, depth + 1) if obj._table is not None else 0)
        if isinstance(obj, (list, tuple)):
            return sum(walk(x, depth + 1) for x in obj)
        if isinstance(obj, dict):
            return sum(walk(x, depth + 1) for x in obj.values())
        if isinstance(obj, BRDF):
            return sum(walk(x, depth + 1) for x in vars(obj).values())
        return 0

    return walk(brdf, 0)


def _direction(theta_deg: float, phi_deg: float = PHI_O) -> np.ndarray:
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def _eta(y: np.ndarray) -> float:
    y = np.where(np.isfinite(y), y, 0.0)
    m2 = float(np.mean(y * y))
    return float(np.mean(y)) ** 2 / m2 if m2 > 0 else 0.0


def sampling_efficiency(brdf, n: int = 1 << 16, seed: int = 0) -> dict:
    """eta = E[w]^2 / E[w^2] of the luminance of ``brdf.sample``'s weight at each theta_o of
    :data:`THETAS` (phi_o = 40 deg), ``n`` samples each."""
    rng = np.random.default_rng(seed)
    out = {}
    for theta in THETAS:
        wo = np.broadcast_to(_direction(theta), (n, 3))
        s = brdf.sample(wo, rng.random((n, 3)))
        out[f"{theta:g}"] = _eta(metrics.luminance(s.weight))
    return out


def _hemisphere(rng, n):
    u = rng.random((n, 2))
    u[:, 0] = 1.0 - u[:, 0]
    from brdf.models import warps

    return warps.sample_uniform_hemisphere(u)


def _rates(brdf, n: int, repeats: int, timer, seed: int) -> tuple[float, float, float]:
    rng = np.random.default_rng(seed)
    wi, wo, u = _hemisphere(rng, n), _hemisphere(rng, n), rng.random((n, 3))
    ev = n / timer(lambda: brdf.eval(wi, wo), repeats)
    pdf = n / timer(lambda: brdf.pdf(wi, wo), repeats)
    sample = n / timer(lambda: brdf.sample(wo, u), repeats)
    return ev, pdf, sample


def _file_bytes(path) -> int | None:
    try:
        return os.path.getsize(path) if path else None
    except OSError:
        return None


def _render():
    """The lit-sphere module, or None where it is not available."""
    try:
        from . import render
    except ImportError:
        return None
    return render if hasattr(render, "lit_sphere") and hasattr(render, "image_error") else None


def run_ladder(source, rungs=None, pairs: int = metrics.DEFAULT_PAIRS, seed: int = 0, service: bool = False,
               progress=None, material_id: str | None = None, quick: bool = False, rate_pairs: int | None = None,
               repeats: int | None = None, eta_samples: int | None = None, image_size: int | None = None,
               timer=best_time) -> LadderResult:
    """Build and measure every rung of ``source`` (a spec, a table file, a BRDF or a
    :class:`Material`); see the module notes for the figures.

    Parameters
    ----------
    rungs : the :class:`Rung` list (default :func:`default_rungs`); skipped rungs are reported
    pairs : direction pairs of the error E (the project states errors on >= 2^20)
    seed : seeds the fits; the error pairs use ``ERROR_SEED + seed``
    service : also measure the rates over a ``brdf serve`` subprocess (binary, 65,536-pair batches)
    progress : ``progress(text)`` called as each step starts
    quick : the quick ladder and smaller samples (a smoke run, not a measurement to quote)
    rate_pairs, repeats, eta_samples, image_size : sizes of the measurements (defaults by ``quick``)
    timer : ``timer(fn, repeats) -> seconds`` (default :func:`best_time`)

    A rung that raises stops the run (the exception propagates, its files are removed).
    """
    say = progress or (lambda text: None)
    mat = source if isinstance(source, Material) else material(source, material_id)
    if rungs is None:
        rungs = default_rungs(mat.spec, measured=mat.measured, quick=quick)
    names = [r.name for r in rungs]
    if len(set(names)) != len(names):
        raise ValueError("rung names must be unique in a ladder")
    rate_pairs = rate_pairs or (1 << 15 if quick else 1 << 18)
    repeats = repeats or (2 if quick else 3)
    eta_samples = eta_samples or (1 << 12 if quick else 1 << 16)
    render = _render()
    image_size = image_size or (64 if quick else 256)
    settings = {"pairs": int(pairs), "error_seed": ERROR_SEED + int(seed), "seed": int(seed),
                "rate_pairs": int(rate_pairs), "repeats": int(repeats), "eta_samples": int(eta_samples),
                "image_size": int(image_size) if render else None, "quick": bool(quick), "service": bool(service),
                "cores": os.cpu_count(), "image_error": None if render else
                "brdf.tabulate.render is not available: no lit-sphere images"}
    seconds = {"build": 0.0, "measure": 0.0, "service": 0.0, "images": 0.0}
    results: list[RungResult] = []
    images = {}
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="brdf-ladder-") as workdir:
        if render is not None:
            say(f"{mat.id}: lit sphere of the reference")
            t0 = time.perf_counter()
            images["reference"] = render.lit_sphere(mat.reference, size=image_size)
            seconds["images"] += time.perf_counter() - t0
        built = []
        cache: dict = {}
        for k, rung in enumerate(rungs):
            res = RungResult(rung.name, rung.kind, dict(rung.params), skipped=rung.skip)
            results.append(res)
            if rung.skip:
                say(f"{mat.id}: [{k + 1}/{len(rungs)}] {rung.name}: skipped ({rung.skip})")
                continue
            say(f"{mat.id}: [{k + 1}/{len(rungs)}] {rung.name}: build")
            ctx = BuildContext(mat, workdir, seed, quick, cache)
            t0 = time.perf_counter()
            try:
                brdf = rung.build(ctx)
            except RungUnavailable as e:
                res.skipped = f"not built: {e}"
                say(f"{mat.id}: [{k + 1}/{len(rungs)}] {rung.name}: {res.skipped}")
                continue
            finally:
                seconds["build"] += time.perf_counter() - t0
            res.build_s, res.spec, res.info = float(ctx.build_s), ctx.spec, ctx.info
            res.disk_bytes = _file_bytes(ctx.file)
            say(f"{mat.id}: [{k + 1}/{len(rungs)}] {rung.name}: measure")
            t0 = time.perf_counter()
            res.eval_rate, res.pdf_rate, res.sample_rate = _rates(brdf, rate_pairs, repeats, timer, seed + 11)
            res.error = float(metrics.projected_rmse(brdf, mat.reference, n=int(pairs), seed=ERROR_SEED + int(seed)))
            res.eta = sampling_efficiency(brdf, eta_samples, seed=seed + 13)
            res.memory_bytes = int(memory_bytes(brdf))
            res.measure_s = time.perf_counter() - t0
            seconds["measure"] += res.measure_s
            say(f"{mat.id}: [{k + 1}/{len(rungs)}] {rung.name}: E {100 * res.error:.4g} %, "
                f"{res.eval_rate / 1e6:.3g} M evals/s (built in {res.build_s:.1f} s, "
                f"measured in {res.measure_s:.1f} s)")
            if render is not None:
                t0 = time.perf_counter()
                images[rung.name] = render.lit_sphere(brdf, size=image_size)
                res.image_error = float(render.image_error(images[rung.name], images["reference"]))
                seconds["images"] += time.perf_counter() - t0
            built.append((res, ctx.service_spec, brdf))
        if service:
            say(f"{mat.id}: service: starting brdf serve")
            t0 = time.perf_counter()
            measure_service(built, rate_pairs, repeats, timer, seed + 17, say)
            seconds["service"] += time.perf_counter() - t0
    seconds["total"] = time.perf_counter() - t_start
    return LadderResult(mat.id, mat.note, mat.measured, settings, results, seconds, images or None)


# -- over the service -----------------------------------------------------------------------
#: ``measure(built, n, repeats, timer, seed, say)`` of the service layer, registered by the ``brdf``
#: command and the benchmark (:func:`register_service_rates`); this layer does not import it
_service_rates: Callable | None = None


def register_service_rates(measure: Callable) -> None:
    """Register the function that measures rungs over HTTP for ``service=True``
    (:func:`brdf.service.rates.measure_service`)."""
    global _service_rates
    _service_rates = measure


def measure_service(built, n: int, repeats: int, timer, seed: int, say=lambda text: None) -> None:
    """The registered service measurement of ``built`` ((result, service spec, brdf) per rung)."""
    if _service_rates is None:
        raise RuntimeError("service rates need the service layer: brdf.service.rates.measure_service "
                           "is registered by the brdf command (brdf.tabulate.ladder.register_service_rates)")
    _service_rates(built, n, repeats, timer, seed, say)


# -- choosing -------------------------------------------------------------------------------
#: the kinds that are the material itself rather than a representation built from it
SELF_KINDS = ("exact", "reference")


def _measured(result: LadderResult, built_only: bool = False):
    return [(i, r) for i, r in enumerate(result.rungs) if r.error is not None and r.eval_rate
            and not (built_only and r.kind in SELF_KINDS)]


def pareto_front(result: LadderResult, built_only: bool = False) -> list[int]:
    """Indices of the rungs on the Pareto front of (time per eval query, E): those that no
    other rung matches or beats in both and beats in one; ordered from fastest to most exact.
    ``built_only``: among the representations built from the material (no ``exact`` or
    ``reference`` rung), which shows the trade-off where the exact model beats them all."""
    pts = sorted(((1.0 / r.eval_rate, r.error, i) for i, r in _measured(result, built_only)))
    front = []
    best_e, best_t = math.inf, math.inf  # the lowest E so far, and the first (fastest) time with it
    for t, e, i in pts:
        # everything before (t, e) in this order is at least as fast: it dominates (t, e) unless
        # it is slower-or-equal in E, or the same point
        if e < best_e:
            best_e, best_t = e, t
            front.append(i)
        elif e == best_e and t == best_t:
            front.append(i)
    return front


def fastest_within(result: LadderResult, max_error: float, built_only: bool = False) -> RungResult | None:
    """The rung with the highest eval rate among those with E <= ``max_error`` (None if none);
    ``built_only``: among the representations built from the material."""
    ok = [r for _, r in _measured(result, built_only) if r.error <= max_error]
    return max(ok, key=lambda r: r.eval_rate) if ok else None


# -- reports --------------------------------------------------------------------------------
def _bytes(n) -> str:
    if n is None:
        return "-"
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n) < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0


def _num(x, fmt="{:.3g}") -> str:
    return "-" if x is None else fmt.format(x)


def _best(r) -> str:
    return f"`{r.name}` (E {100 * r.error:.3g} %, {r.eval_rate / 1e6:.3g} M evals/s)" if r else "none within it"


def markdown(results: list[LadderResult]) -> str:
    """A markdown section per material: one row per rung, then the headline and the front."""
    out = []
    service = any(r.service for res in results for r in res.rungs)
    for res in results:
        front = {res.rungs[i].name for i in pareto_front(res) + pareto_front(res, built_only=True)}
        header = ["representation", "E (%)", "image err (%)", "eval M/s", "pdf M/s", "sample M/s"]
        if service:
            header += ["service eval / pdf / sample M/s"]
        header += ["memory", "disk", "build s", "eta " + " / ".join(f"{t:g}" for t in THETAS)]
        lines = [f"### {res.material}", "", f"Reference: {res.reference}.", "",
                 "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        skipped = []
        for r in res.rungs:
            if r.skipped:
                skipped.append(f"`{r.name}` ({r.skipped})")
                continue
            name = f"**{r.name}**" if r.name in front else r.name
            row = [name, _num(None if r.error is None else 100 * r.error, "{:.4g}"),
                   _num(None if r.image_error is None else 100 * r.image_error, "{:.3g}"),
                   _num(r.eval_rate and r.eval_rate / 1e6), _num(r.pdf_rate and r.pdf_rate / 1e6),
                   _num(r.sample_rate and r.sample_rate / 1e6)]
            if service:
                row.append(" / ".join(_num(r.service[k] / 1e6) for k in ("eval", "pdf", "sample"))
                           if r.service else "-")
            row += [_bytes(r.memory_bytes), _bytes(r.disk_bytes), _num(r.build_s, "{:.2f}"),
                    " / ".join(_num(v, "{:.2g}") for v in (r.eta or {}).values()) or "-"]
            lines.append("| " + " | ".join(row) + " |")
        lines.append("")
        for budget in BUDGETS:
            best, built = fastest_within(res, budget), fastest_within(res, budget, built_only=True)
            text = f"- fastest within {100 * budget:g} %: " + _best(best)
            if best is not None and best.kind in SELF_KINDS:
                text += "; built from it: " + _best(built)
            lines.append(text)
        if skipped:
            lines.append("- skipped: " + "; ".join(skipped))
        s = res.seconds
        lines.append(f"- took {s['total']:.0f} s: builds {s['build']:.0f} s, measurements {s['measure']:.0f} s, "
                     f"images {s['images']:.0f} s, service {s['service']:.0f} s")
        lines.append("")
        out.append("\n".join(lines))
    st = results[0].settings if results else {}
    out.append(f"Bold: on the Pareto front of (time per eval, E), of all rungs or of those built from the "
               f"material (all but `exact` / `reference`). E: {metrics.METRIC_NAME}, "
               f"{st.get('pairs', 0):,} pairs (seed {st.get('error_seed')}, independent of the builds); "
               f"rates: best of {st.get('repeats')} on {st.get('rate_pairs', 0):,} random queries, "
               f"{st.get('cores')} cores; eta at theta_o (deg), {st.get('eta_samples', 0):,} samples each."
               + (" Quick run: smaller samples and fewer rungs." if st.get("quick") else ""))
    return "\n".join(out) + "\n"




def plot_tradeoff(result: LadderResult, path) -> None:
    """Error E against time per eval query, log-log, one labelled marker per rung, the Pareto
    front drawn; written as PNG to ``path`` (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    marks = {"exact": "*", "reference": "*", "table": "s", "neural": "o", "adaptive": "D", "analytic-fit": "^"}
    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=100)
    try:
        pts = _measured(result)
        positive = [r.error for _, r in pts if r.error > 0]
        floor = min(positive) / 10 if positive else 1e-7  # where E = 0 is drawn on a log axis

        def _floor(e):
            return max(e, floor)

        for kind in KINDS:
            sel = [(i, r) for i, r in pts if r.kind == kind]
            if not sel:
                continue
            ax.scatter([1e9 / r.eval_rate for _, r in sel], [_floor(r.error) for _, r in sel],
                       marker=marks[kind], s=50, label=kind, zorder=3)
            for _, r in sel:
                ax.annotate(r.name + (" (E=0)" if r.error <= 0 else ""), (1e9 / r.eval_rate, _floor(r.error)),
                            textcoords="offset points", xytext=(4, 3), fontsize=7)
        for built, style, label in ((False, "--", "Pareto front"),
                                    (True, ":", "Pareto front of the built representations")):
            front = [result.rungs[i] for i in pareto_front(result, built_only=built)]
            if len(front) > 1 or (front and not built):
                ax.step([1e9 / r.eval_rate for r in front], [_floor(r.error) for r in front], where="post",
                        color="grey" if not built else "black", linestyle=style, zorder=2, label=label)
        for budget in BUDGETS:
            ax.axhline(budget, color="lightgrey", linewidth=0.8, zorder=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time per eval query (ns, in-process)")
        ax.set_ylabel("error E (projected relative RMSE)")
        ax.set_title(f"{result.material}: error against time")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)


def plot_spheres(result: LadderResult, path) -> bool:
    """The lit spheres side by side (reference first), a false-colour error image under each;
    PNG to ``path``. False where no images were rendered."""
    if not result.images:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import render

    names = list(result.images)
    errs = {r.name: r.image_error for r in result.rungs}
    fig, axes = plt.subplots(2, len(names), figsize=(1.6 * len(names), 3.6), dpi=100, squeeze=False)
    try:
        ref = result.images["reference"]
        exposure = render.auto_exposure(ref)  # one exposure for all: the spheres compare
        for k, name in enumerate(names):
            img = result.images[name]
            axes[0][k].imshow(render.to_display(img, exposure))
            axes[1][k].imshow(render.false_colour(render.error_image(img, ref)))
            e = errs.get(name)
            axes[0][k].set_title(name if name == "reference" else f"{name}\n{100 * (e or 0):.2g} %", fontsize=6)
            for a in (axes[0][k], axes[1][k]):
                a.set_xticks([])
                a.set_yticks([])
        fig.suptitle(f"{result.material}: lit spheres (top), error (bottom)", fontsize=8)
        fig.tight_layout()
        fig.savefig(path, format="png")
    finally:
        plt.close(fig)
    return True


def file_stem(material_id: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in material_id)


def write_outputs(results: list[LadderResult], out_dir, md_name: str = "tradeoff.md",
                  json_name: str = "tradeoff.json", image_prefix: str = "tradeoff-", image_dir=None) -> list[str]:
    """Write the markdown table, the JSON of every figure and per material the two plots
    (``<prefix><id>.png``, ``<prefix><id>-spheres.png``) into ``out_dir`` (plots into
    ``image_dir``, default the same). Every file is made in a hidden staging folder beside it
    and renamed into place only when all are made, so a failure leaves no file of this run."""
    image_dir = out_dir if image_dir is None else image_dir
    targets = []
    staging = []
    try:
        for folder in dict.fromkeys([os.fspath(out_dir), os.fspath(image_dir)]):
            os.makedirs(folder, exist_ok=True)
            staging.append(tempfile.mkdtemp(prefix=".tradeoff-", dir=folder))
        stage = dict(zip(dict.fromkeys([os.fspath(out_dir), os.fspath(image_dir)]), staging))

        def staged(folder, name):
            tmp = os.path.join(stage[os.fspath(folder)], name)
            targets.append((tmp, os.path.join(os.fspath(folder), name)))
            return tmp

        if md_name:
            with open(staged(out_dir, md_name), "w", encoding="utf-8") as f:
                f.write(markdown(results))
        if json_name:
            with open(staged(out_dir, json_name), "w", encoding="utf-8") as f:
                json.dump([r.to_json() for r in results], f, indent=1, allow_nan=False)
                f.write("\n")
        for res in results:
            stem = image_prefix + file_stem(res.material)
            plot_tradeoff(res, staged(image_dir, stem + ".png"))
            tmp = os.path.join(stage[os.fspath(image_dir)], stem + "-spheres.png")
            if plot_spheres(res, tmp):
                targets.append((tmp, os.path.join(os.fspath(image_dir), stem + "-spheres.png")))
        umask = os.umask(0)
        os.umask(umask)
        for tmp, final in targets:
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, final)
        return [final for _, final in targets]
    finally:
        for folder in staging:
            shutil.rmtree(folder, ignore_errors=True)


# -- the command ----------------------------------------------------------------------------
def resolve_sources(sources) -> list[tuple[str, object]]:
    """(id, spec or table path) of each SOURCE: a material ``.json`` (one or a list), a table
    file, or a material id of the registered resolvers (:func:`brdf.tabulate.cli.resolve_id`,
    as ``brdf bake`` and ``brdf fit`` read it: ``chrome`` is the shipped fit of MERL's chrome;
    the ``brdf`` command registers the service's catalog, so ``copper-cook-torrance`` and
    ``merl-chrome`` work there). ``ValueError`` for a bad one."""
    from . import cli

    out = []
    for source in sources:
        jobs = cli.expand_source(source)
        out += [(job.id, job.path if job.path is not None else job.spec) for job in jobs]
    ids = [i for i, _ in out]
    dup = next((i for i in ids if ids.count(i) > 1), None)
    if dup is not None:
        raise ValueError(f"{dup}: given twice (one ladder per material id)")
    return out


def _terminate_as_interrupt():
    """SIGTERM (a ``kill``, a CI timeout) raises KeyboardInterrupt from here on, so that a
    terminated run, like an interrupted one, removes its temporary files and leaves no
    output; returns a function that puts the previous handler back."""
    import signal
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = signal.signal(signal.SIGTERM, interrupt)
    return lambda: signal.signal(signal.SIGTERM, previous)


def run_tradeoff(args) -> int:
    """``brdf tradeoff SOURCE...``: the ladder of each source, written into ``--out``."""
    from .cli import UsageError

    try:
        import matplotlib  # noqa: F401 - the plots need it; say so before hours of work
    except ImportError:
        raise UsageError("brdf tradeoff draws its plots with matplotlib: install the 'plot' extra") from None
    pairs = args.pairs or (QUICK_PAIRS if args.quick else metrics.DEFAULT_PAIRS)
    if pairs < 1024:
        raise UsageError(f"--pairs: expected at least 1024, got {pairs}")
    try:
        sources = resolve_sources(args.sources)
        materials = [material(src, mid) for mid, src in sources]
        full = [default_rungs(m.spec, m.measured, args.quick) for m in materials]
        if args.rungs:  # a name must be on some material's ladder (``exact`` is on analytic ones only)
            select_rungs([r for rungs in full for r in rungs], args.rungs)
        ladders = [[r for r in rungs if not args.rungs or r.name in args.rungs or r.kind in args.rungs]
                   for rungs in full]
    except ValueError as e:
        raise UsageError(str(e)) from None
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise UsageError(f"--out: {args.out} exists and is not a folder")

    def progress(text):
        print(f"tradeoff: {text}", file=sys.stderr, flush=True)

    results = []
    restore = _terminate_as_interrupt()
    try:
        for m, rungs in zip(materials, ladders):
            results.append(run_ladder(m, rungs, pairs=pairs, seed=args.seed, service=args.service,
                                      progress=progress, quick=args.quick))
        written = write_outputs(results, args.out)
    except KeyboardInterrupt:
        print("brdf: tradeoff interrupted; nothing written", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - one line, and no partial output
        print(f"brdf: tradeoff failed ({type(e).__name__}: {str(e)[:300]}); nothing written", file=sys.stderr)
        return 1
    finally:
        restore()
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    for res in results:
        for budget in BUDGETS:
            best = fastest_within(res, budget)
            print(f"{res.material}: fastest within {100 * budget:g} %: "
                  + (f"{best.name} (E {100 * best.error:.3g} %)" if best else "none"), file=sys.stderr)
    if args.json:
        print(json.dumps([r.to_json() for r in results], indent=1, allow_nan=False))
    return 0


def add_command(sub: argparse._SubParsersAction) -> None:
    """Register ``brdf tradeoff`` on ``sub`` (called by :func:`brdf.tabulate.cli.add_commands`)."""
    p = sub.add_parser("tradeoff", help="measure every representation of materials: speed against error",
                       description="Run the representation ladder (tables, neural fits, ...) of each SOURCE "
                                   "and write a markdown table, a JSON file of every figure and PNG plots.")
    p.add_argument("sources", nargs="+", metavar="SOURCE",
                   help="catalog id, .json material(s), .binary/.exr table, or material id")
    p.add_argument("--out", default="tradeoff", metavar="DIR", help="output folder (default ./tradeoff)")
    p.add_argument("--json", action="store_true", help="also print the JSON of every figure on stdout")
    p.add_argument("--quick", action="store_true", help="fewer rungs and smaller samples (a smoke run)")
    p.add_argument("--service", action="store_true", help="also measure the rates over a brdf serve subprocess")
    p.add_argument("--rungs", nargs="+", default=None, metavar="NAME", help="only these rungs (names or kinds)")
    p.add_argument("--pairs", type=int, default=None, metavar="N",
                   help=f"pairs of the error E (default {metrics.DEFAULT_PAIRS:,}; --quick {QUICK_PAIRS:,})")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.set_defaults(func=run_tradeoff)

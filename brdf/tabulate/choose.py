"""Choosing a representation by error budget: the ``"auto"`` spec.

``{"model": "auto", "source": SPEC, "max_error": 0.005, "optimize": "eval"}`` resolves to
the cheapest representation of ``SOURCE`` whose error E (:mod:`brdf.tabulate.metrics`, the
projected relative RMSE of luminance) can be shown to be within ``max_error``, and tells
what it chose (:func:`describe`; the service shows the same in ``GET /v1/materials/{id}``).

Parameters
----------
==========  ================================================  =====  ===========================  =========
name        meaning                                           unit   range                        default
==========  ================================================  =====  ===========================  =========
source      spec of the BRDF to represent (the reference)     --     a spec (not "auto")          required
max_error   the budget: E of the chosen representation        --     (0, 1), open                 required
optimize    the cost to minimise                              --     eval | sample | memory       eval
consider    representation kinds that may be chosen           --     table, adaptive, analytic,   all
                                                                     exact (exact always is)
pairs       direction pairs of each measured E                --     4096 to 2^24                 2^18
==========  ================================================  =====  ===========================  =========

Candidates
----------
* ``table``: half-angle tables baked from the source at :data:`TABLE_SHAPES` (16 x 16 x 32
  up to MERL's 90 x 90 x 180, sqrt theta_h), each with ``linear`` and ``nearest`` lookup;
* ``adaptive``: the adaptive table ``{"model": "table", "source": S, "max_error": t}``
  (:mod:`brdf.tabulate.tables.adaptive`, when that module is installed) with a target
  ``t`` = :data:`ADAPTIVE_TARGET` x the budget, so that the independent check has room;
* ``analytic``: analytic fits (:mod:`brdf.tabulate.fit_analytic`, when installed) of the
  models :data:`FIT_MODELS`, one lobe (a fit takes tens of seconds: the chooser's one-time
  cost, stored with the choice);
* ``exact``: the source itself (E = 0), the fallback when nothing else is within budget.

Cost model
----------
``memory``: the bytes the representation's lookup holds: a table's float64 values
(bins x channels x 8) plus, for the linear lookup, its packed float32 array (bins x
(channels + 1) x 4); sampling structures, built on a first ``sample``, are not counted.
For the others (exact source, fits, adaptive tables after their build) the numpy arrays
reachable from the built BRDF after one ``eval``. Ties go to the faster eval.

``eval`` / ``sample``: an expected rate in M queries/s per representation kind, fixed and
documented, from the project's benchmark figures (``docs/benchmarks.md``, models section of
2026-12-17, 2 cores): for an analytic model the *slowest* case the benchmark lists for it
(:data:`RATES`), for a table the baked tables' slowest figure (eval 23.7, sample 8.26 M/s);
the nearest lookup at the ratio the tables section measured (8.03 / 13.9 of linear); an
adaptive table as a linear table; a ``sum`` of terms (the form of most analytic fits) at
1 / sum(1 / rate of each term); a model with no figure at :data:`UNKNOWN_RATE`. A fit is
ordered by its lobe model's rate (an upper bound) and costed by its spec once fitted. Ties
go to fewer bytes. The ordering is therefore deterministic: it does not depend on this machine.

Candidates are measured in order of cost; a candidate whose cost is known only once it is
built (a fit's bytes) is ordered by a lower bound, so scanning goes on until the next
candidate's cost cannot beat the best qualifying one. The adaptive table is searched last,
only for ``memory`` (for a rate it ties with the fixed tables, at a search's cost) and only
where a fixed table is within budget and it could be smaller: for a budget no fixed grid
reaches, its search could grow to 256 bins per axis (hundreds of MB, minutes).

Confidence
----------
Each E is measured on ``pairs`` direction pairs (uniform on the hemisphere, seed
:data:`MEASURE_SEED`, a stream no builder here uses: bakes read bin centres, the bake's own
error and the fits and adaptive searches use seeds 0, 1, ...). E^2 = sum a / sum b is a ratio
of means of per-pair terms a = ((Y' - Y) c)^2 and b = (Y c)^2; its standard error by the
delta method (Cochran, *Sampling Techniques*, 1977, sec. 6.4) is
sqrt(mean((a - E^2 b)^2) / n) / mean(b), and the one-sided 95 % upper confidence bound is
``E_upper = sqrt(E^2 + 1.645 se)``. A candidate is chosen only if ``E_upper <= max_error``.
The bound is asymptotic: a lobe much narrower than ``1 / pairs`` of the hemisphere's
pairs may go unseen by any finite sample.

Caching
-------
A choice is stored as a JSON file named for the SHA-256 of the canonical JSON of (chooser
version, source, budget, optimize, kinds, pairs): its chosen spec and E figures and what was
considered. A second resolution reads it and builds only the chosen representation (no
measurement). The folder: the ``cache_dir`` argument, else the one set by
:func:`set_default_cache_dir` (the service sets ``<data folder>/choices``, so that every
worker reads the choices its scenes made), else ``BRDF_CHOICE_DIR``, else
``$XDG_CACHE_HOME/brdf/choices`` (``~/.cache/brdf/choices``). Files are written atomically;
an unreadable or mismatching file is ignored and replaced.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
import math
import os
import threading
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from brdf import models
from brdf.models.registry import parse_spec

from . import metrics
from .memory import held_bytes

#: bump when a change would make stored choices wrong (ordering, candidates, confidence)
CHOOSER_VERSION = 2
OPTIMIZE = ("eval", "sample", "memory")
KINDS = ("table", "adaptive", "analytic", "exact")
DEFAULT_PAIRS = 1 << 18
MIN_PAIRS, MAX_PAIRS = 4096, 1 << 24
CONFIDENCE = 0.95
#: one-sided 95 % quantile of the standard normal
Z_ONE_SIDED = 1.6448536269514722
#: seed of the measuring pairs (a stream of its own)
MEASURE_SEED = 0x19_B0D6E7
CONFIDENCE_METHOD = "delta method for the ratio sum(err^2)/sum(ref^2), one-sided upper bound"
TABLE_SHAPES = ((16, 16, 32), (32, 32, 64), (45, 45, 90), (64, 64, 128), (90, 90, 180))
TABLE_INTERPOLATIONS = ("linear", "nearest")
FIT_MODELS = ("ward", "microfacet")
#: options of each fit: its own stated E is not used (the chooser measures), so few pairs
FIT_OPTIONS = {"error_pairs": 4096}
ADAPTIVE_TARGET = 0.6
ADAPTIVE_MIN_BINS = 8

#: (eval, sample) M queries/s: slowest case of each model in docs/benchmarks.md (2026-12-17)
RATES = {
    "lambert": (275.0, 42.9), "phong": (53.1, 20.8), "phong-normalized": (44.2, 19.6),
    "blinn-phong": (32.0, 17.5), "ward": (48.9, 12.6), "ashikhmin-shirley": (43.2, 11.9),
    "oren-nayar": (26.9, 16.0), "microfacet": (17.7, 6.35), "cook-torrance": (24.4, 12.6),
    "blinn-torrance-sparrow": (21.8, 8.96), "nbrdf": (2.28, 1.72), "neural": (3.73, 1.76),
    "table": (23.7, 8.26),
}
NEAREST_EVAL_RATIO = 8.03 / 13.9
UNKNOWN_RATE = (1.0, 1.0)
COST_MODEL = ("memory: bytes the lookup holds; eval/sample: fixed M queries/s per kind from "
              "docs/benchmarks.md (slowest case per model; tables 23.7 / 8.26, nearest eval x 0.58)")
#: choices remembered in memory by key (in front of the disk)
MEMO_SIZE = 1024

log = logging.getLogger("brdf.tabulate")
_memo: "OrderedDict[str, dict]" = OrderedDict()
_memo_lock = threading.Lock()
_default_cache_dir: Path | None = None
#: a lock per key being chosen (threads choosing the same wait for the first)
_choosing: dict[str, threading.Lock] = {}
_choosing_lock = threading.Lock()


# -- the spec --------------------------------------------------------------------------------
def check_auto_spec(spec) -> dict:
    """The checked request of an auto spec: source, max_error, optimize, consider, pairs.

    Raises ``ValueError`` naming the field: a missing source, ``max_error`` not a number in
    the open interval (0, 1), an unknown ``optimize`` or kind, a bad pair count."""
    spec = parse_spec(spec)
    known = {"model", "source", "max_error", "optimize", "consider", "pairs"}
    for key in spec:
        if key not in known:
            raise ValueError(f"auto.{key}: unknown parameter (accepted: {', '.join(sorted(known - {'model'}))})")
    if "source" not in spec:
        raise ValueError("auto.source: missing (the spec of the BRDF to represent)")
    source = parse_spec(spec["source"])
    if source.get("model") == "auto":
        raise ValueError("auto.source: an auto spec cannot be the source (give its own source)")
    x = spec.get("max_error")
    if x is None:
        raise ValueError("auto.max_error: missing (the budget of E, a number in (0, 1))")
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"auto.max_error: expected a number in (0, 1), got {x!r}")
    if not 0.0 < float(x) < 1.0:  # NaN too
        raise ValueError(f"auto.max_error: {x} is outside (0, 1)")
    optimize = spec.get("optimize", "eval")
    if optimize not in OPTIMIZE:
        raise ValueError(f"auto.optimize: {optimize!r} is not one of {list(OPTIMIZE)}")
    consider = spec.get("consider", list(KINDS))
    if (not isinstance(consider, list) or not consider
            or not all(isinstance(k, str) and k in KINDS for k in consider)):
        raise ValueError(f"auto.consider: expected a non-empty list of {list(KINDS)}, got {consider!r}")
    pairs = spec.get("pairs", DEFAULT_PAIRS)
    if isinstance(pairs, bool) or not isinstance(pairs, int) or not MIN_PAIRS <= pairs <= MAX_PAIRS:
        raise ValueError(f"auto.pairs: expected an integer in [{MIN_PAIRS}, {MAX_PAIRS}], got {pairs!r}")
    kinds = sorted(set(consider) | {"exact"}, key=KINDS.index)
    return {"source": json.loads(json.dumps(source)), "max_error": float(x), "optimize": optimize,
            "consider": kinds, "pairs": int(pairs)}


def available_kinds() -> list[str]:
    """The kinds whose modules are installed (adaptive tables and analytic fits are optional)."""
    out = ["table"]
    if importlib.util.find_spec("brdf.tabulate.tables.adaptive") is not None:
        out.append("adaptive")
    if importlib.util.find_spec("brdf.tabulate.fit_analytic") is not None:
        out.append("analytic")
    return out + ["exact"]


def cache_key(request: dict) -> str:
    """Canonical JSON of what a choice depends on (the cache's key)."""
    kinds = [k for k in request["consider"] if k in available_kinds()]
    fits = {"models": list(FIT_MODELS), "options": FIT_OPTIONS} if "analytic" in kinds else None
    return json.dumps({"chooser": CHOOSER_VERSION, "source": request["source"],
                       "max_error": request["max_error"], "optimize": request["optimize"],
                       "kinds": kinds, "pairs": request["pairs"], "confidence": CONFIDENCE, "fits": fits},
                      sort_keys=True, separators=(",", ":"))


# -- the cache -------------------------------------------------------------------------------
def set_default_cache_dir(folder) -> None:
    """Set this process's folder of stored choices (``None``: back to the user cache)."""
    global _default_cache_dir
    _default_cache_dir = None if folder is None else Path(folder)


def cache_folder(cache_dir=None) -> Path:
    """Where choices are stored (see the module notes for the order)."""
    if cache_dir is not None:
        return Path(cache_dir)
    if _default_cache_dir is not None:
        return _default_cache_dir
    if os.environ.get("BRDF_CHOICE_DIR"):
        return Path(os.environ["BRDF_CHOICE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "brdf" / "choices"


def _record_path(folder: Path, key: str) -> Path:
    return folder / (hashlib.sha256(key.encode()).hexdigest()[:40] + ".json")


def _remember(key: str, record: dict) -> None:
    with _memo_lock:
        _memo[key] = record
        _memo.move_to_end(key)
        while len(_memo) > MEMO_SIZE:
            _memo.popitem(last=False)


def forget_memory() -> None:
    """Forget the choices remembered in memory (the disk keeps them)."""
    with _memo_lock:
        _memo.clear()


def read_choice(key: str, cache_dir=None) -> dict | None:
    """The stored choice of ``key`` (memory, then disk), or ``None``. A file that is not a
    whole record of this key (corrupted, truncated, another chooser version) is ignored."""
    with _memo_lock:
        record = _memo.get(key)
    if record is not None:
        return record
    path = _record_path(cache_folder(cache_dir), key)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, UnicodeDecodeError) as e:
        log.warning("stored choice %s ignored (%s)", path.name, e)
        return None
    if not _valid_record(record, key):
        log.warning("stored choice %s ignored (not a record of this request)", path.name)
        return None
    _remember(key, record)
    return record


def _valid_record(record, key: str) -> bool:
    if not isinstance(record, dict) or record.get("key") != key:
        return False
    chosen = record.get("chosen")
    return (isinstance(chosen, dict) and isinstance(chosen.get("spec"), dict) and chosen.get("kind") in KINDS
            and all(isinstance(chosen.get(k), (int, float)) for k in ("error", "error_upper", "bytes")))


def write_choice(key: str, record: dict, cache_dir=None) -> None:
    """Store a choice atomically (a reader sees all of it or none); a failure is logged."""
    _remember(key, record)
    folder = cache_folder(cache_dir)
    path = _record_path(folder, key)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f".{path.stem}.{os.getpid()}.{threading.get_ident()}.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(record, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        log.warning("choice not stored in %s (%s)", folder, e.strerror or e)


# -- candidates and their costs --------------------------------------------------------------
def _rate(model: str, interpolation: str | None = None) -> tuple[float, float]:
    ev, sa = RATES.get(model, UNKNOWN_RATE)
    if interpolation == "nearest":
        ev *= NEAREST_EVAL_RATIO
    return ev, sa


def spec_rate(spec: dict) -> tuple[float, float]:
    """Expected (eval, sample) M queries/s of a spec by the cost model (module notes)."""
    model = spec.get("model")
    if model == "sum" and isinstance(spec.get("terms"), list) and spec["terms"]:
        rates = [spec_rate(t) if isinstance(t, dict) else UNKNOWN_RATE for t in spec["terms"]]
        return tuple(1.0 / sum(1.0 / r[i] for r in rates) for i in (0, 1))
    if model == "table" and "max_error" in spec:
        return _rate("table", "linear")
    if model == "table":
        return _rate("table", spec.get("interpolation", "linear"))
    return _rate(model if isinstance(model, str) else "")


def table_lookup_bytes(shape, channels: int, interpolation: str) -> int:
    """Bytes a baked table's lookup holds (see the module's cost model)."""
    bins = int(np.prod(shape))
    return bins * channels * 8 + (bins * (channels + 1) * 4 if interpolation == "linear" else 0)


def _candidates(request: dict, channels: int) -> list[dict]:
    """Every candidate with its a-priori cost (exact for tables, a lower bound where the
    bytes are known only after the build)."""
    source = request["source"]
    kinds = set(request["consider"]) & set(available_kinds())
    out = []
    if "table" in kinds:
        for shape in TABLE_SHAPES:
            for interpolation in TABLE_INTERPOLATIONS:
                out.append({"kind": "table", "shape": list(shape), "interpolation": interpolation,
                            "spec": {"model": "table", "source": source, "shape": list(shape),
                                     "theta_h": "sqrt", "interpolation": interpolation},
                            "bytes": table_lookup_bytes(shape, channels, interpolation),
                            "bytes_known": True, "rate": _rate("table", interpolation)})
    if "adaptive" in kinds:
        target = round(ADAPTIVE_TARGET * request["max_error"], 12)
        # lower bound of its bytes: the search's first grid
        out.append({"kind": "adaptive", "target": target,
                    "spec": {"model": "table", "source": source, "max_error": target},
                    "bytes": table_lookup_bytes((ADAPTIVE_MIN_BINS,) * 3, channels, "linear"),
                    "bytes_known": False, "rate": _rate("table", "linear")})
    if "analytic" in kinds:
        for model in FIT_MODELS:
            out.append({"kind": "analytic", "fit_model": model, "spec": None, "bytes": 0,
                        "bytes_known": False, "rate": _rate(model)})
    out.append({"kind": "exact", "spec": source, "bytes": None, "bytes_known": False,
                "rate": spec_rate(source)})
    return out


_PRIORITY = {"exact": 0, "table": 1, "adaptive": 2, "analytic": 3}


def _cost(c: dict, optimize: str) -> tuple:
    """Sort key: smaller is cheaper (exact first on ties: it needs no build)."""
    ev, sa = c["rate"]
    b = c["bytes"] if c["bytes"] is not None else 0
    if optimize == "memory":
        return (b, -ev, _PRIORITY[c["kind"]])
    return (-(ev if optimize == "eval" else sa), b, _PRIORITY[c["kind"]])


# -- measuring -------------------------------------------------------------------------------
class Reference:
    """The source's luminance (times both cosines) on ``n`` measuring pairs: the same pairs
    as :func:`brdf.tabulate.metrics.projected_rmse` draws for that seed. Only the values are
    kept (8 bytes a pair); each batch's pairs are drawn again from its seed when used."""

    def __init__(self, brdf, n: int, seed: int = MEASURE_SEED, batch: int = 1 << 18):
        self.seeds = np.random.SeedSequence(seed).spawn((n + batch - 1) // batch)
        self.sizes = [min(batch, n - i * batch) for i in range(len(self.seeds))]
        self.values = [metrics.luminance(brdf.eval(wi, wo)) * w for wi, wo, w in self.pairs()]
        self.n = n

    def pairs(self):
        """(wi, wo, cos theta_i cos theta_o) of each batch."""
        for s, m in zip(self.seeds, self.sizes):
            wi, wo = metrics.random_pairs(m, seed=s)
            yield wi, wo, wi[:, 2] * wo[:, 2]


def measure(brdf, reference: Reference) -> tuple[float, float]:
    """(E, its one-sided 95 % upper bound) of ``brdf`` against the reference's pairs.

    Sums over batches: sum a, sum b, and sum (a - r b)^2 expanded as sum a^2 - 2 r sum ab +
    r^2 sum b^2 (per-pair terms a = (error)^2, b = (reference)^2, see the module notes)."""
    sa = sb = saa = sab = sbb = 0.0
    for (wi, wo, w), y in zip(reference.pairs(), reference.values):
        a = (metrics.luminance(brdf.eval(wi, wo)) * w - y) ** 2
        b = y * y
        sa, sb = sa + float(a.sum()), sb + float(b.sum())
        saa, sab, sbb = saa + float(a @ a), sab + float(a @ b), sbb + float(b @ b)
    n = reference.n
    if sb <= 0:
        return (0.0, 0.0) if sa == 0 else (math.inf, math.inf)
    r = sa / sb
    var_d = max(saa - 2.0 * r * sab + r * r * sbb, 0.0) / n
    se = math.sqrt(var_d / n) / (sb / n)
    if not math.isfinite(r) or not math.isfinite(se):
        return math.inf, math.inf
    return math.sqrt(r), math.sqrt(r + Z_ONE_SIDED * se)


def build(spec: dict):
    """Build a representation from its spec (the one place the chooser builds; tests count it)."""
    return models.from_spec(spec)


def _fit(source: dict, model: str):
    from .fit_analytic import fit_analytic  # optional module

    return fit_analytic(source, model, lobes=1, seed=0, **FIT_OPTIONS).spec


def _public(c: dict) -> dict:
    """What a choice records of one candidate."""
    out = {"kind": c["kind"], "spec": c["spec"], "bytes": c["bytes"] if c["bytes_known"] else None,
           "rate_M_per_s": {"eval": c["rate"][0], "sample": c["rate"][1]}, "status": c.get("status", "not measured")}
    for k in ("shape", "interpolation", "fit_model", "target", "error", "error_upper", "build_seconds", "reason"):
        if k in c:
            out[k] = c[k]
    return out


def is_chosen(spec, cache_dir=None) -> bool:
    """Whether the choice for auto spec ``spec`` is stored (in memory or on disk): resolving
    it then measures nothing and builds only the chosen representation."""
    return read_choice(cache_key(check_auto_spec(spec)), cache_dir) is not None


def choose(spec, cache_dir=None, use_cache: bool = True) -> dict:
    """The choice for an auto spec: read from the cache, or measured and stored.

    Returns the record (JSON-serialisable): ``chosen`` (kind, spec, shape or size, bytes,
    expected rates, E and its upper bound), ``considered`` (every candidate, measured or
    not, in order of cost), ``fallback`` (True when nothing but the exact source was
    shown within budget), the confidence and the cost model. ``record["brdf"]`` is not
    stored: see :func:`resolve` for the built representation."""
    record, _ = _choose(check_auto_spec(spec), cache_dir, use_cache)
    return record


def _choose(request: dict, cache_dir, use_cache: bool):
    key = cache_key(request)
    if use_cache:
        record = read_choice(key, cache_dir)
        if record is not None:
            return {**record, "cached": True}, None
    with _choosing_lock:  # one choice per key at a time: a second caller waits, then reads it
        lock = _choosing.setdefault(key, threading.Lock())
    try:
        with lock:
            if use_cache:
                record = read_choice(key, cache_dir)
                if record is not None:
                    return {**record, "cached": True}, None
            return _measure_and_choose(request, key, cache_dir)
    finally:
        with _choosing_lock:
            if not lock.locked():
                _choosing.pop(key, None)


def _measure_and_choose(request: dict, key: str, cache_dir):
    t0 = time.perf_counter()
    reference_brdf = build(request["source"])
    channels = int(reference_brdf.channels)
    ref = Reference(reference_brdf, request["pairs"])
    budget, optimize = request["max_error"], request["optimize"]
    cands = _candidates(request, channels)
    exact = next(c for c in cands if c["kind"] == "exact")
    reference_brdf.eval(np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0]]))
    exact["bytes"] = held_bytes(reference_brdf)
    exact["bytes_known"] = True
    cands.sort(key=lambda c: _cost(c, optimize))
    best, best_brdf = None, None
    held = []  # keeps each shape's bake shared by its two lookups while choosing

    def consider(c):
        nonlocal best, best_brdf
        if best is not None and _cost(c, optimize) >= _cost(best, optimize):
            c["status"] = "not measured: cannot be cheaper than the choice"
            return
        if c["kind"] == "exact":
            brdf, (e, up) = reference_brdf, (0.0, 0.0)
            c["build_seconds"] = 0.0
        else:
            t1 = time.perf_counter()
            try:
                if c["kind"] == "analytic":
                    c["spec"] = _fit(request["source"], c["fit_model"])
                brdf = build(c["spec"])
                e, up = measure(brdf, ref)
            except (ValueError, TypeError, ImportError, OSError, MemoryError) as err:
                c["status"] = "failed"
                c["reason"] = str(err).splitlines()[0][:300] if str(err) else type(err).__name__
                return
            c["build_seconds"] = time.perf_counter() - t1
            if not c["bytes_known"]:
                c["bytes"] = _bytes_of(brdf, c, channels)
                c["bytes_known"] = True
            if c["kind"] == "analytic":
                c["rate"] = spec_rate(c["spec"])
            held.append(brdf)
        c["error"], c["error_upper"] = e, up
        ok = up <= budget
        c["status"] = "within budget" if ok else "over budget"
        if ok and (best is None or _cost(c, optimize) < _cost(best, optimize)):
            best, best_brdf = c, brdf

    for c in cands:
        if c["kind"] != "adaptive":
            consider(c)
    # an adaptive search only where a fixed table is within budget: it then ends on a grid of
    # that order, where a budget no fixed grid reaches could take it to 256 bins per axis;
    # and only for memory: for a rate it ties with the fixed table, at a search's cost
    for c in cands:
        if c["kind"] == "adaptive":
            if optimize != "memory":
                c["status"] = "not measured: as fast as a fixed table (searched for memory only)"
            elif best["kind"] != "table":
                c["status"] = "not measured: searched only when a fixed table is within budget"
            else:
                consider(c)
    fallback = best["kind"] == "exact"
    chosen = _public(best)
    for k in ("shape", "interpolation", "fit_model"):
        chosen.setdefault(k, None)
    chosen["status"] = "chosen"
    record = {
        "key": key, "chooser": CHOOSER_VERSION,
        "request": {k: request[k] for k in ("source", "max_error", "optimize", "consider", "pairs")},
        "chosen": chosen, "fallback": fallback,
        "note": ("no representation was shown within the budget: the exact source is used" if fallback
                 and best is not cands[0] else
                 "the exact source is the cheapest representation" if fallback else
                 f"{best['kind']} within the budget at {CONFIDENCE:.0%} confidence"),
        "metric": metrics.METRIC_NAME, "pairs": request["pairs"], "seed": MEASURE_SEED,
        "confidence": CONFIDENCE, "confidence_method": CONFIDENCE_METHOD, "cost_model": COST_MODEL,
        "considered": [_public(c) for c in cands], "choose_seconds": time.perf_counter() - t0,
    }
    write_choice(key, record, cache_dir)
    return {**record, "cached": False}, best_brdf


def _bytes_of(brdf, c: dict, channels: int) -> int:
    shape = getattr(brdf, "shape", None)
    if c["kind"] == "adaptive" and isinstance(shape, tuple) and len(shape) == 3:
        c["shape"] = list(shape)
        return table_lookup_bytes(shape, channels, "linear")
    return held_bytes(brdf)


# -- resolving -------------------------------------------------------------------------------
def choice_and_representation(spec, cache_dir=None):
    """(the choice's record, the chosen BRDF if it was just measured, else ``None``): for a
    caller that builds the representation later and wants what was built kept meanwhile."""
    return _choose(check_auto_spec(spec), cache_dir, use_cache=True)


def resolve(spec, cache_dir=None):
    """The BRDF of an auto spec: the chosen representation, built (once: from the stored
    choice when there is one), with its choice in ``brdf.choice`` (:func:`describe`)."""
    record, brdf = choice_and_representation(spec, cache_dir)
    if brdf is None:
        brdf = build(record["chosen"]["spec"])
    try:
        brdf.choice = {k: v for k, v in record.items() if k != "key"}
    except AttributeError:  # a BRDF with slots: wrap it in nothing, just say so in the log
        log.warning("auto: the chosen %s cannot record its choice", type(brdf).__name__)
    return brdf


def from_spec(spec: dict):
    """The ``"auto"`` factory (registered by :func:`brdf.tabulate.specs.register`)."""
    return resolve(spec)


def summary(choice: dict) -> dict:
    """The short form of a choice (a scene's answer): what was chosen, E, bytes, rate."""
    c = choice["chosen"]
    return {"representation": c["kind"], "shape": c.get("shape"), "interpolation": c.get("interpolation"),
            "fit_model": c.get("fit_model"), "error": c["error"], "error_upper": c["error_upper"],
            "confidence": choice["confidence"], "max_error": choice["request"]["max_error"],
            "optimize": choice["request"]["optimize"], "bytes": c["bytes"], "rate_M_per_s": c["rate_M_per_s"],
            "fallback": choice["fallback"], "cached": choice.get("cached", False), "note": choice["note"]}


def describe(brdf) -> dict | None:
    """What an auto spec chose for ``brdf`` (or a choice's record): representation kind,
    shape or size, E and its upper bound, confidence, bytes, expected rate, and what was
    considered (``None`` for a BRDF that was not chosen by budget)."""
    choice = brdf if isinstance(brdf, dict) else getattr(brdf, "choice", None)
    if not isinstance(choice, dict):
        return None
    c = choice["chosen"]
    return {
        "representation": c["kind"], "spec": c["spec"], "shape": c.get("shape"),
        "interpolation": c.get("interpolation"), "fit_model": c.get("fit_model"),
        "error": c["error"], "error_upper": c["error_upper"], "max_error": choice["request"]["max_error"],
        "optimize": choice["request"]["optimize"], "confidence": choice["confidence"],
        "confidence_method": choice["confidence_method"], "pairs": choice["pairs"], "metric": choice["metric"],
        "bytes": c["bytes"], "rate_M_per_s": c["rate_M_per_s"], "fallback": choice["fallback"],
        "note": choice["note"], "cost_model": choice["cost_model"], "cached": choice.get("cached", False),
        "considered": [{k: v for k, v in x.items() if k != "spec"} for x in choice["considered"]],
    }


DESCRIPTION = ("The cheapest representation (table, adaptive table, analytic fit or the source) whose "
               "measured error E is within max_error at 95 % confidence")
PARAMS_DESCRIBED = [
    {"name": "source", "kind": "spec", "meaning": "spec of the BRDF to represent", "unit": "", "default": None,
     "required": True},
    {"name": "max_error", "kind": "float", "meaning": "budget of E (open interval)", "unit": "", "range": [0.0, 1.0],
     "default": None, "required": True},
    {"name": "optimize", "kind": "choice", "meaning": "cost to minimise", "unit": "", "choices": list(OPTIMIZE),
     "default": "eval", "required": False},
    {"name": "consider", "kind": "choices", "meaning": "kinds that may be chosen (exact always)", "unit": "",
     "choices": list(KINDS), "default": list(KINDS), "required": False},
    {"name": "pairs", "kind": "int", "meaning": "direction pairs of each measured E", "unit": "",
     "range": [MIN_PAIRS, MAX_PAIRS], "default": DEFAULT_PAIRS, "required": False},
]


def registry_info() -> dict:
    """What :func:`brdf.models.list_models` publishes of ``"auto"``."""
    return {"description": DESCRIPTION, "energy_conserving": False, "parameters": PARAMS_DESCRIBED}


# -- the command line ------------------------------------------------------------------------
def run_command(args) -> int:
    """``brdf choose SOURCE --max-error E``: choose (or read the stored choice) and print it."""
    from .cli import UsageError
    from .ladder import resolve_sources

    try:
        found = resolve_sources([args.source])
        if len(found) != 1:
            raise ValueError(f"{args.source}: holds {len(found)} materials; choose takes exactly one")
        source = found[0][1]
        if isinstance(source, str):  # a table file
            source = {"model": "table", "path": os.path.abspath(source)}
        try:
            max_error = float(args.max_error)
        except ValueError:
            raise ValueError(f"--max-error: expected a number in (0, 1), got {args.max_error!r}") from None
        spec = {"model": "auto", "source": source, "max_error": max_error, "optimize": args.optimize}
        if args.pairs is not None:
            spec["pairs"] = _int_arg(args.pairs, "--pairs")
        if args.consider is not None:
            spec["consider"] = [k.strip() for k in args.consider.split(",") if k.strip()]
        record = choose(spec, cache_dir=args.cache_dir)
    except ValueError as e:
        raise UsageError(str(e).splitlines()[0] if str(e) else "bad input") from None
    d = describe(record)
    d["cached"] = record.get("cached", False)
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    shape = "x".join(map(str, d["shape"])) + f" {d['interpolation']}" if d["shape"] else d["fit_model"] or ""
    print(f"{args.source}: {d['representation']} {shape}".rstrip()
          + f", E = {100 * d['error']:.4f} % (<= {100 * d['error_upper']:.4f} % at {d['confidence']:.0%}), "
          f"{d['bytes']} bytes, {d['rate_M_per_s']['eval']:g} M eval/s, {d['rate_M_per_s']['sample']:g} M sample/s"
          + (" (stored choice)" if d["cached"] else ""))
    print(d["note"])
    for c in d["considered"]:
        what = c["kind"] + (" " + "x".join(map(str, c["shape"])) if c.get("shape") else "") + (
            f" {c['interpolation']}" if c.get("interpolation") else "") + (f" {c['fit_model']}" if c.get("fit_model")
                                                                           else "")
        err = f"  E {100 * c['error']:.4f} % (<= {100 * c['error_upper']:.4f} %)" if "error" in c else ""
        print(f"  {what}: {c['status']}{err}")
    return 0


def _int_arg(text, flag: str) -> int:
    try:
        return int(text)
    except (TypeError, ValueError):
        raise ValueError(f"{flag}: expected an integer, got {text!r}") from None


def add_command(sub) -> None:
    """Register ``brdf choose`` on the ``brdf`` subcommands."""
    p = sub.add_parser("choose", help="choose the cheapest representation of a source within an error budget",
                       description="Resolve {\"model\": \"auto\", \"source\": SOURCE, \"max_error\": E, \"optimize\": "
                                   "O}: measure candidates (tables, adaptive tables, analytic fits, the source) in "
                                   "order of cost and print the one chosen, with its E and 95 % upper bound.")
    p.add_argument("source", metavar="SOURCE", help="catalog id, .json material, .binary/.exr table, or material id")
    p.add_argument("--max-error", dest="max_error", required=True, metavar="E", help="budget of E, in (0, 1)")
    p.add_argument("--optimize", default="eval", metavar="O", help="eval | sample | memory (default eval)")
    p.add_argument("--pairs", default=None, metavar="N", help=f"pairs of each measured E (default {DEFAULT_PAIRS})")
    p.add_argument("--consider", default=None, metavar="K,K", help="kinds: " + ",".join(KINDS) + " (default all)")
    p.add_argument("--cache-dir", dest="cache_dir", default=None, metavar="DIR", help="folder of stored choices")
    p.add_argument("--json", action="store_true", help="print the whole description as JSON")
    p.set_defaults(func=run_command)

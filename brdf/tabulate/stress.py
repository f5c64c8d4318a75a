"""Stress report: the adversarial suite of the tests, run at run time on any BRDF.

:func:`run_stress` feeds every model and representation (or the specs given) the input a
renderer or a hostile client may send, and counts, per BRDF, the answers that break the
contract of :mod:`brdf.models.base`:

* directions at the pole and on the horizon, grazing (89.9999 deg, z = 1e-200), one ulp
  below the horizon (z = -5e-324, ``np.nextafter(0, -1)``) and one above, mirror and
  opposite pairs, unnormalised, denormal (5e-324) and huge (1e300, 1.8e308) components,
  zero vectors, NaN and Inf; the same rows as float32 (huge ones overflow to Inf,
  denormal ones flush to 0: both then invalid);
* uniforms at 0, 1e-300, 0.5, 1 - 2^-53 and exactly 1 (and NaN/Inf rows);
* parameters at both ends of each range declared in the model's ``params``
  (:mod:`brdf.models.params`), see :func:`default_specs`;
* a huge batch (2^22 rows by default) of random directions over the whole sphere with
  magnitudes from 1e-298 to 1e298, processed in chunks of :data:`CHUNK_ROWS`; the peak of
  the memory numpy allocates meanwhile (``tracemalloc``) must stay within
  :data:`MEMORY_PER_CHUNK_ROW` bytes per chunk row, a bound set by the chunk, not by the batch.

What is counted (each count is a defect; the tolerances are those of
``tests/test_invariants.py`` and ``tests/test_stress.py``, never looser):

``nonfinite`` / ``negative``
    NaN/Inf, or negative, values of eval, pdf, sample pdf, weight or wi.
``invalid_nonzero``
    invalid input (a NaN/Inf/zero direction, a NaN/Inf uniform) giving f, pdf or a sample
    weight or pdf other than 0.
``below_horizon_nonzero``
    a valid pair with cos theta <= 0 on either side giving f or pdf other than 0 (a sample
    from such a wo must fail).
``bad_sample``
    a sample with pdf > 0 whose wi is not above the horizon or not of unit length
    (relative 1e-9), or one with pdf 0 and a weight other than 0.
``pdf_mismatch``
    ``pdf(sample.wi, wo)`` differs from ``sample.pdf`` by more than :data:`SAMPLE_RTOL`
    (relative), on random uniforms at the viewing directions :data:`VIEWS`.
``weight_mismatch``
    ``sample.weight`` differs from ``eval(wi, wo) cos theta_i / sample.pdf`` by more than
    :data:`SAMPLE_RTOL` relative plus 1e-12 max(1, max expected) absolute.
``albedo_over_1``
    for an instance with ``energy_conserving`` true (the attribute of
    :class:`brdf.models.base.BRDF`, set per instance by models whose conservation depends on
    their parameters; the data-driven representations declare False, meaning "not
    guaranteed"), a view and channel whose directional albedo exceeds 1 by more than the
    margin of its estimate. Two estimates, each with its own margin: an independent
    half-vector Gauss-Legendre quadrature of ``eval`` (:func:`quadrature_albedo`; margin
    :data:`QUAD_TOL` plus the difference to the same quadrature at half the resolution),
    and the model's own Monte Carlo estimate ``BRDF.albedo(wo, 2^16)`` (margin
    :data:`MC_SIGMAS` standard errors plus :data:`QUAD_TOL`).
``reciprocity``
    pairs with ``|f(wi, wo) - f(wo, wi)| > rtol |f(wo, wi)| + 1e-4 rtol max f`` (rtol
    :data:`RECIPROCITY_RTOL`, or :data:`RECIPROCITY_RTOL_BY_MODEL` for the float32 ONNX
    graph). The project has no attribute for reciprocity: every model it registers is
    reciprocal (the invariant tests check it for each), so every BRDF is checked unless it
    sets ``reciprocal = False`` (its error is then reported, not counted).
``float32_mismatch``
    eval or pdf of float32 rows (strided views, as the service passes request rows) that
    differ from the answer for their float64 copy.
``warnings`` / ``errors`` / ``memory``
    numpy (or other) warnings emitted, exceptions raised by a call, a huge-batch peak over
    the bound.

The reference checks (the quadrature, the unit-sphere geometry) are numpy code of this
module, independent of the models' own math.

    brdf stress [SOURCE...] [--json] [--out FILE] [--pairs N] [--huge-rows N] [--seed S]

(:func:`add_command`) stresses every model of the registry, or the SOURCEs, resolved as
``brdf bake`` resolves them (a material ``.json``, a ``.binary``/``.exr`` table, a material
or catalog id) or an ``.onnx`` fit; prints the markdown report (``--json``: the JSON) or
writes it atomically to ``--out``. Exit status 1 on any defect (or a default spec that
could not be built), 0 when clean, 2 on bad input with a one-line message.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import time
import tracemalloc
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from .files import write_text_atomically

#: random pairs (reciprocity, float32 rows) and samples per viewing direction
PAIRS = 1 << 15
#: samples per view of the Monte Carlo albedo (as ``BRDF.albedo``'s default)
ALBEDO_SAMPLES = 1 << 16
#: rows of the huge batch, and the rows of each of its chunks
HUGE_ROWS = 1 << 22
CHUNK_ROWS = 1 << 16
#: bound on the peak of numpy's allocations while a chunked huge batch runs, per chunk row
#: (a 2^16-row chunk: 128 MiB); the batch's own wi, wo and u alone would need 72 bytes a row
MEMORY_PER_CHUNK_ROW = 2048
#: relative tolerance of pdf(sample.wi) against sample.pdf and of the sample weight
SAMPLE_RTOL = 1e-7
WEIGHT_ATOL = 1e-12
RECIPROCITY_RTOL = 1e-9
#: the ONNX graph runs in float32: (wi, wo) and (wo, wi) differ by its rounding (worst ~5e-4)
RECIPROCITY_RTOL_BY_MODEL = {"neural": 2e-3}
#: absolute tolerance of the albedo quadrature, and the Monte Carlo margin in standard errors
QUAD_TOL = 2e-4
MC_SIGMAS = 5.0
#: half-vector quadrature nodes (theta_h, phi_h); the coarse check uses half of each
QUAD_NODES = (256, 384)
#: viewing directions (theta_o, phi_o) in degrees of the sampling and albedo checks
VIEWS = ((0.0, 0.0), (60.0, 0.0), (60.0, 45.0), (85.0, 0.0), (85.0, 110.0))

#: the defect counts, in report order
COUNTS = ("nonfinite", "negative", "invalid_nonzero", "below_horizon_nonzero", "bad_sample",
          "pdf_mismatch", "weight_mismatch", "albedo_over_1", "reciprocity", "float32_mismatch",
          "warnings", "errors", "memory")

#: one line per count, for the report
LEGEND = {
    "nonfinite": "NaN/Inf in eval, pdf, sample pdf, weight or wi",
    "negative": "negative eval, pdf, sample pdf or weight",
    "invalid_nonzero": "a NaN/Inf/zero direction or a NaN/Inf uniform answered with f, pdf or weight != 0",
    "below_horizon_nonzero": "a valid pair below the horizon (1 ulp below included) answered with f or pdf != 0",
    "bad_sample": "a sample with pdf > 0 and wi not above the horizon or not unit (1e-9), or pdf 0 and weight != 0",
    "pdf_mismatch": "pdf(sample.wi) off sample.pdf by more than the relative tolerance",
    "weight_mismatch": "sample.weight off f cos(theta_i) / pdf by more than the relative tolerance",
    "albedo_over_1": "an energy-conserving instance's albedo (quadrature or Monte Carlo) over 1 + its margin",
    "reciprocity": "pairs with f(wi, wo) != f(wo, wi) beyond the relative tolerance",
    "float32_mismatch": "float32 rows answered otherwise than their float64 copy",
    "warnings": "warnings emitted (numpy's included)",
    "errors": "exceptions raised, or answers of the wrong shape",
    "memory": "the chunked huge batch's peak over the bound",
}

_ONE_MINUS = float(np.nextafter(1.0, 0.0))  # 1 - 2^-53
_BELOW = float(np.nextafter(0.0, -1.0))  # one ulp below the horizon: -5e-324
_MAX = float(np.finfo(np.float64).max)


# -- the adversarial rows ----------------------------------------------------------------
def _dir(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def adversarial_directions() -> np.ndarray:
    """(K, 3) float64 directions: pole, horizon, grazing, 1 ulp below and above the
    horizon, denormal, huge, zero, NaN and Inf rows."""
    t89 = _dir(89.9999, 30.0)
    wo = _dir(60.0, 20.0)
    rows = [
        [0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [1e-8, 0.0, 1.0], [-0.0, -0.0, 1.0],  # the pole
        [0.0, 0.0, 5e-324],                    # the pole, denormal length
        [1.0, 0.0, 0.0], [0.0, -1.0, 0.0],     # on the horizon
        [1.0, 0.0, _BELOW], [0.6, -0.8, _BELOW], [0.0, 1.0, -np.finfo(float).tiny],  # 1 ulp below
        [1.0, 0.0, 5e-324], [0.0, 1.0, 5e-324],  # 1 ulp above
        t89, -t89 * [1, 1, -1], [1.0, 0.0, 1e-200], [-1.0, 0.0, 1e-300], [1.0, 0.0, 1e-16],  # grazing
        wo, wo * [-1, -1, 1], -wo,             # a view, its mirror, its opposite
        [0.3, -0.2, 5.0],                      # unnormalised
        [1e300, 1e300, 1e300], [_MAX, 0.0, _MAX], [-_MAX, _MAX, _MAX], [1e-300, 0.0, 1e-300],
        [5e-324, 5e-324, 5e-324], [5e-324, 0.0, 1e-310],  # huge, tiny, denormal
        [0.0, 0.0, -1.0],
        [0.0, 0.0, 0.0], [-0.0, 0.0, -0.0],    # zero: invalid
        [np.nan, 0.0, 1.0], [0.0, np.inf, 1.0], [0.0, 0.0, -np.inf], [np.inf, np.inf, np.inf],
        [0.0, 0.0, np.nan],
    ]
    return np.array(rows, dtype=np.float64)


_ADVERSARIAL = adversarial_directions()
_ADVERSARIAL.setflags(write=False)

#: uniforms at the ends of [0, 1) and beyond: 0, 1e-300, 0.5, 1 - 2^-53, exactly 1
U_EDGES = np.array([0.0, 1e-300, 0.5, _ONE_MINUS, 1.0])


def _invalid(w) -> np.ndarray:
    """Rows the interface treats as invalid: any NaN/Inf component, or all zero."""
    w = np.asarray(w)
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    return ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(z)) | ((x == 0) & (y == 0) & (z == 0))


def _below(w, invalid=None) -> np.ndarray:
    """Valid rows with cos theta <= 0 (the sign of z survives normalisation)."""
    w = np.asarray(w)
    return ~(_invalid(w) if invalid is None else invalid) & (w[:, 2] <= 0)


def _classify(wi, wo) -> tuple[np.ndarray, np.ndarray]:
    """(pairs with an invalid side, valid pairs below the horizon on a side)."""
    bi, bo = _invalid(wi), _invalid(wo)
    bad = bi | bo
    return bad, ~bad & ((np.asarray(wi)[:, 2] <= 0) | (np.asarray(wo)[:, 2] <= 0))


def _f32(a) -> np.ndarray:
    with np.errstate(over="ignore", under="ignore"):
        return np.asarray(a).astype(np.float32)


def _unit_sphere(rng, n: int, upper: bool = False) -> np.ndarray:
    """Uniform directions over the sphere (or the upper hemisphere)."""
    z = rng.random(n) if upper else 2.0 * rng.random(n) - 1.0
    phi = 2.0 * np.pi * rng.random(n)
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _mirror(w) -> np.ndarray:
    return w * np.array([-1.0, -1.0, 1.0])


# -- tallies -----------------------------------------------------------------------------
@dataclass
class ModelStress:
    """The stress report of one BRDF: its defect ``counts`` (see the module docstring),
    ``figures`` (worst errors, albedo, memory peak) and ``notes`` (exceptions, skips)."""

    name: str
    spec: dict
    counts: dict = field(default_factory=lambda: {k: 0 for k in COUNTS})
    figures: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def defects(self) -> int:
        return int(sum(self.counts.values()))

    def add(self, key: str, n) -> None:
        self.counts[key] += int(n)

    def worst(self, key: str, value: float) -> None:
        value = float(value)
        if key not in self.figures or value > self.figures[key]:
            self.figures[key] = value

    def to_dict(self) -> dict:
        return {"name": self.name, "spec": self.spec, "defects": self.defects, **asdict(self)}


@dataclass
class StressReport:
    """Per BRDF reports, the settings and tolerances used, and specs that could not be built."""

    models: list
    settings: dict
    skipped: list = field(default_factory=list)

    @property
    def defects(self) -> int:
        return sum(m.defects for m in self.models)

    def to_dict(self) -> dict:
        return {"defects": self.defects, "settings": self.settings,
                "models": [m.to_dict() for m in self.models], "skipped": self.skipped}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=False, default=_jsonable) + "\n"

    def to_markdown(self) -> str:
        s = self.settings
        short = {"nonfinite": "non-finite", "negative": "negative", "invalid_nonzero": "invalid != 0",
                 "below_horizon_nonzero": "below != 0", "bad_sample": "bad sample",
                 "pdf_mismatch": "pdf mismatch", "weight_mismatch": "weight mismatch",
                 "albedo_over_1": "albedo > 1", "reciprocity": "reciprocity", "float32_mismatch": "float32",
                 "warnings": "warnings", "errors": "errors", "memory": "memory"}
        lines = [
            "# Stress report",
            "",
            "Generated by `brdf stress` (`brdf.tabulate.stress`), which feeds each BRDF below the",
            "adversarial input of the tests (with no SOURCE: every model of the registry at its",
            "parameter corners, and every representation). Each count is a defect (the columns are",
            "explained below the table).",
            "",
            f"**{self.defects} defects** in {len(self.models)} BRDFs"
            + (f" ({len(self.skipped)} specs skipped)" if self.skipped else "") + ".",
            "",
            f"Settings: {s['pairs']} random pairs and samples per view, views (theta_o, phi_o) "
            f"{', '.join(f'({t:g}, {p:g})' for t, p in s['views'])} deg; albedo by quadrature "
            f"({s['quad_nodes'][0]} x {s['quad_nodes'][1]} half-vector nodes, margin {s['quad_tol']:g} + "
            f"the difference to half the resolution) and by `BRDF.albedo` ({s['albedo_samples']} samples, "
            f"margin {s['mc_sigmas']:g} standard errors + {s['quad_tol']:g}); pdf and weight relative "
            f"tolerance {s['sample_rtol']:g}; reciprocity relative tolerance {s['reciprocity_rtol']:g} "
            f"({', '.join(f'{k} {v:g}' for k, v in s['reciprocity_rtol_by_model'].items())}); huge batch "
            f"{s['huge_rows']} rows in chunks of {s['chunk_rows']} ({s['huge_batch']}), peak within "
            f"{s['memory_per_chunk_row']} bytes per chunk row; seed {s['seed']}.",
            "",
            "| BRDF | " + " | ".join(short[k] for k in COUNTS) + " | defects | max reciprocity error "
            "| max albedo (quadrature / MC) | huge-batch peak MiB |",
            "|" + "---|" * (len(COUNTS) + 5),
        ]
        for m in self.models:
            fig = m.figures
            alb = "-" if "albedo_quadrature" not in fig else \
                f"{fig['albedo_quadrature']:.4f} / {fig.get('albedo_mc', float('nan')):.4f}" + \
                ("" if fig.get("energy_conserving") else " (not claimed)")
            peak = f"{fig['huge_peak_bytes'] / 2**20:.1f}" if "huge_peak_bytes" in fig else "-"
            rec = f"{fig['reciprocity_error']:.2g}" if "reciprocity_error" in fig else "-"
            lines.append(f"| `{m.name}` | " + " | ".join(str(m.counts[k]) for k in COUNTS)
                         + f" | **{m.defects}** | {rec} | {alb} | {peak} |")
        lines += ["", "## What each column counts", ""] + [f"- **{short[k]}**: {LEGEND[k]}" for k in COUNTS]
        lines += ["- **max albedo**: the largest over views and channels; *not claimed*: the instance "
                  "declares `energy_conserving = False`, so an albedo over 1 is no defect"]
        notes = [(m.name, n) for m in self.models for n in m.notes]
        if notes:
            lines += ["", "## Notes", ""] + [f"- `{name}`: {n}" for name, n in notes]
        if self.skipped:
            lines += ["", "## Skipped", ""] + [f"- `{x['name']}`: {x['reason']}" for x in self.skipped]
        lines += ["", "## Specs", ""] + [f"- `{m.name}`: `{json.dumps(m.spec, default=_jsonable)}`"
                                         for m in self.models]
        return "\n".join(lines) + "\n"


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


# -- the checks --------------------------------------------------------------------------
def _count_eval(t: ModelStress, f, p, bad, below) -> None:
    """Counts of one eval/pdf answer: ``bad`` rows are invalid input, ``below`` valid rows
    below the horizon on either side."""
    t.add("nonfinite", np.count_nonzero(~np.isfinite(f)) + np.count_nonzero(~np.isfinite(p)))
    t.add("negative", np.count_nonzero(f < 0) + np.count_nonzero(p < 0))
    t.add("invalid_nonzero", np.count_nonzero(f[bad] != 0) + np.count_nonzero(p[bad] != 0))
    t.add("below_horizon_nonzero", np.count_nonzero(f[below] != 0) + np.count_nonzero(p[below] != 0))


def _shape_ok(t: ModelStress, what: str, arr, shape) -> bool:
    if np.shape(arr) != shape:
        t.add("errors", 1)
        t.notes.append(f"{what}: shape {np.shape(arr)}, expected {shape}")
        return False
    return True


def _eval_pdf(t: ModelStress, brdf, wi, wo, bad, below) -> None:
    n = wi.shape[0]
    f = brdf.eval(wi, wo)
    p = brdf.pdf(wi, wo)
    if _shape_ok(t, "eval", f, (n, brdf.channels)) & _shape_ok(t, "pdf", p, (n,)):
        _count_eval(t, f, p, bad, below)


def _sample(t: ModelStress, brdf, wo, u, bad):
    """Counts of one sample answer; ``bad`` rows (invalid or below-horizon wo, non-finite u)
    must fail (pdf 0, weight 0). Returns the sample, or None if its shapes are wrong."""
    s = brdf.sample(wo, u)
    n = u.shape[0]
    if not (_shape_ok(t, "sample.wi", s.wi, (n, 3)) & _shape_ok(t, "sample.pdf", s.pdf, (n,))
            & _shape_ok(t, "sample.weight", s.weight, (n, brdf.channels))):
        return None
    t.add("nonfinite", sum(np.count_nonzero(~np.isfinite(a)) for a in s))
    t.add("negative", np.count_nonzero(s.pdf < 0) + np.count_nonzero(s.weight < 0))
    t.add("invalid_nonzero", np.count_nonzero(s.pdf[bad] != 0) + np.count_nonzero(s.weight[bad] != 0))
    ok = s.pdf > 0
    with np.errstate(all="ignore"):
        length = np.sqrt(np.sum(np.where(np.isfinite(s.wi), s.wi, 0.0) ** 2, axis=1))
    wrong = ok & ((s.wi[:, 2] <= 0) | ~(np.abs(length - 1.0) <= 1e-9) | ~np.all(np.isfinite(s.wi), axis=1))
    t.add("bad_sample", np.count_nonzero(wrong) + np.count_nonzero(s.weight[~ok] != 0))
    return s


def check_adversarial(t: ModelStress, brdf) -> None:
    """Every pair of adversarial directions, float64 and float32; sampling at each of them
    with the edge uniforms (and NaN/Inf uniforms)."""
    d = adversarial_directions()
    k = d.shape[0]
    wi, wo = np.repeat(d, k, axis=0), np.tile(d, (k, 1))
    for a, b in ((wi, wo), (_f32(wi), _f32(wo))):
        _eval_pdf(t, brdf, a, b, *_classify(a, b))
    # one (3,) direction broadcasts against the other
    f1 = brdf.eval(d[17], d[18])
    if _shape_ok(t, "eval of (3,) directions", f1, (1, brdf.channels)):
        t.add("nonfinite", np.count_nonzero(~np.isfinite(f1)))
    grid = np.stack(np.meshgrid(U_EDGES, U_EDGES, U_EDGES, indexing="ij"), -1).reshape(-1, 3)
    grid = np.vstack([grid, [[np.nan, 0.5, 0.5], [0.5, np.inf, 0.5], [0.5, 0.5, -np.inf]]])
    uu = np.tile(grid, (k, 1))
    wo_s = np.repeat(d, grid.shape[0], axis=0)
    for w, u in ((wo_s, uu), (_f32(wo_s), _f32(uu))):
        bad = _invalid(w) | _below(w) | ~np.all(np.isfinite(u), axis=1)
        _sample(t, brdf, w, u, bad)


def random_pairs(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    """2n pairs over the upper hemisphere: n uniform, n with wi near the mirror of wo."""
    wo = _unit_sphere(rng, 2 * n, upper=True)
    wi = _unit_sphere(rng, 2 * n, upper=True)
    near = _mirror(wo[n:]) + 0.05 * rng.standard_normal((n, 3))
    near[:, 2] = np.abs(near[:, 2]) + 1e-3
    wi[n:] = near / np.linalg.norm(near, axis=1, keepdims=True)
    return wi, wo


def check_pairs(t: ModelStress, brdf, rng, n: int) -> None:
    """Random pairs: non-negativity, reciprocity, float32 rows against their float64 copy."""
    wi, wo = random_pairs(rng, max(1, n // 2))
    f_io, f_oi = brdf.eval(wi, wo), brdf.eval(wo, wi)
    p = brdf.pdf(wi, wo)
    none = np.zeros(wi.shape[0], dtype=bool)
    _count_eval(t, f_io, p, none, none)
    with np.errstate(all="ignore"):
        finite = np.isfinite(f_io) & np.isfinite(f_oi)
        scale = max(float(np.max(np.abs(f_io[finite]), initial=0.0)), 1e-300)
        model = (brdf.spec or {}).get("model", "")
        rtol = RECIPROCITY_RTOL_BY_MODEL.get(model, RECIPROCITY_RTOL)
        diff = np.abs(f_io - f_oi)
        over = finite & (diff > rtol * np.abs(f_oi) + rtol * 1e-4 * scale)
        rel = np.where(finite, diff / np.maximum(np.maximum(np.abs(f_io), np.abs(f_oi)), 1e-4 * scale), 0.0)
    t.worst("reciprocity_error", float(rel.max(initial=0.0)))
    if getattr(brdf, "reciprocal", True):
        t.add("reciprocity", np.count_nonzero(np.any(over, axis=1)))
    elif np.any(over):
        t.notes.append(f"declares reciprocal = False; {np.count_nonzero(np.any(over, axis=1))} pairs over")
    # float32 request rows, as strided views, with invalid and below-horizon rows
    rows = np.concatenate([wi, wo], axis=1).astype("<f4")
    rows[::17, 2] *= -1.0
    rows[::23, 4] = np.nan
    rows[::29, :3] = 0.0
    a, b = rows[:, :3], rows[:, 3:]
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    for x, y, x64, y64 in ((a, b, a64, b64), (a[:1], b, a64[:1], b64), (a, b[:1], a64, b64[:1])):
        f32, f64 = brdf.eval(x, y), brdf.eval(x64, y64)
        p32, p64 = brdf.pdf(x, y), brdf.pdf(x64, y64)
        if f32.shape != f64.shape or p32.shape != p64.shape:
            t.add("float32_mismatch", max(f64.shape[0], 1))
            continue
        t.add("float32_mismatch", np.count_nonzero(np.any(f32 != f64, axis=1) | (p32 != p64)))


def check_sampling(t: ModelStress, brdf, rng, n: int) -> None:
    """At each view of :data:`VIEWS`, n samples from random uniforms: pdf(sample.wi) against
    sample.pdf and the weight against f cos(theta_i) / pdf."""
    for theta, phi in VIEWS:
        wo = _dir(theta, phi)
        s = _sample(t, brdf, np.broadcast_to(wo, (n, 3)), rng.random((n, 3)), np.zeros(n, dtype=bool))
        if s is None:
            continue
        ok = (s.pdf > 0) & np.all(np.isfinite(s.wi), axis=1) & np.isfinite(s.pdf)
        if not ok.any():
            continue
        wi, spdf = s.wi[ok], s.pdf[ok]
        p = brdf.pdf(wi, wo)
        f = brdf.eval(wi, wo)
        with np.errstate(all="ignore"):
            cos_i = wi[:, 2] / np.sqrt(np.sum(wi * wi, axis=1))  # a non-unit wi is counted as a bad sample
            expect = f * (cos_i / spdf)[:, None]
            t.add("pdf_mismatch", np.count_nonzero(~(np.abs(p - spdf) <= SAMPLE_RTOL * np.abs(spdf))))
            top = float(np.max(np.where(np.isfinite(expect), expect, 0.0), initial=0.0))
            tol = SAMPLE_RTOL * np.abs(expect) + WEIGHT_ATOL * max(1.0, top)
            wrong = ~(np.abs(s.weight[ok] - expect) <= tol)
            t.add("weight_mismatch", np.count_nonzero(np.any(wrong, axis=1)))
            rel = np.abs(p - spdf) / spdf
        t.worst("pdf_error", float(np.max(np.where(np.isfinite(rel), rel, np.inf), initial=0.0)))


@functools.lru_cache(maxsize=4)
def _half_vector_nodes(n_theta: int, n_phi: int):
    """Half vectors and their solid-angle weights: Gauss-Legendre in s with
    theta_h = pi/2 s^2 (dense near the normal, where every specular lobe's half vectors
    gather) and the periodic trapezoid rule in phi_h."""
    x, w = np.polynomial.legendre.leggauss(n_theta)
    s, ws = 0.5 * (x + 1.0), 0.5 * w
    theta = 0.5 * np.pi * s * s
    w_theta = ws * np.pi * s * np.sin(theta)  # dtheta = pi s ds; dwh = sin theta dtheta dphi
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    st = np.sin(t.ravel())
    h = np.stack([st * np.cos(p.ravel()), st * np.sin(p.ravel()), np.cos(t.ravel())], axis=1)
    wh = np.repeat(w_theta, n_phi) * (2.0 * np.pi / n_phi)
    h.setflags(write=False)
    wh.setflags(write=False)
    return h, wh


def quadrature_albedo(brdf, wo, nodes=QUAD_NODES) -> np.ndarray:
    """int f(wi, wo) cos(theta_i) dwi over the upper hemisphere, (C,), in half-vector
    coordinates: wi = 2 (wo.h) h - wo, dwi = 4 (wo.h) dwh."""
    h, wh = _half_vector_nodes(*nodes)
    wo = np.asarray(wo, dtype=np.float64)
    woh = h @ wo
    wi = 2.0 * woh[:, None] * h - wo
    keep = (woh > 0) & (wi[:, 2] > 0)
    wi, w = wi[keep], (wh * 4.0 * woh)[keep]
    f = brdf.eval(wi, wo)
    with np.errstate(all="ignore"):  # a non-finite f is counted elsewhere, not warned of here
        return (f * (wi[:, 2] * w)[:, None]).sum(axis=0)


def check_albedo(t: ModelStress, brdf, seed: int, n: int = ALBEDO_SAMPLES) -> None:
    """Directional albedo at every view by quadrature and by ``brdf.albedo``: defects where
    an energy-conserving instance exceeds 1 beyond the estimate's margin."""
    conserving = bool(getattr(brdf, "energy_conserving", True))
    t.figures["energy_conserving"] = conserving
    for theta, phi in VIEWS:
        wo = _dir(theta, phi)
        fine = quadrature_albedo(brdf, wo)
        coarse = quadrature_albedo(brdf, wo, (QUAD_NODES[0] // 2, QUAD_NODES[1] // 2))
        mc, err = brdf.albedo(wo, n=n, seed=seed, return_error=True)
        mc, err = mc[0], err[0]
        t.worst("albedo_quadrature", float(np.max(fine)))
        t.worst("albedo_mc", float(np.max(mc)))
        if conserving:
            with np.errstate(all="ignore"):
                over = (fine > 1.0 + QUAD_TOL + np.abs(fine - coarse)) | (mc > 1.0 + MC_SIGMAS * err + QUAD_TOL)
            t.add("albedo_over_1", np.count_nonzero(over))


def _huge_chunk(rng, n: int):
    """wi, wo over the whole sphere (normal deviates: uniform in direction) scaled by 2^e,
    e uniform in [-990, 990] (magnitudes 1e-298 .. 1e298), uniforms, and every 64th row
    from the adversarial set."""
    wi = np.ldexp(rng.standard_normal((n, 3)), rng.integers(-990, 991, (n, 1)))
    wo = np.ldexp(rng.standard_normal((n, 3)), rng.integers(-990, 991, (n, 1)))
    u = rng.random((n, 3))
    d = _ADVERSARIAL
    rows = np.arange(0, n, 64)
    wi[rows] = d[rows % d.shape[0]]
    wo[rows] = d[(rows // 64) % d.shape[0]]
    return wi, wo, u


def check_huge(t: ModelStress, brdf, rng, rows: int, chunk: int) -> None:
    """``rows`` random pairs in chunks of ``chunk``: eval, pdf and sample counts, and the
    peak of traced allocations against :data:`MEMORY_PER_CHUNK_ROW` x ``chunk``."""
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        for start in range(0, rows, chunk):
            k = min(chunk, rows - start)
            wi, wo, u = _huge_chunk(rng, k)
            bad_o = _invalid(wo)
            _eval_pdf(t, brdf, wi, wo, *_classify(wi, wo))
            _sample(t, brdf, wo, u, bad_o | _below(wo, bad_o))
            del wi, wo, u
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        if started:
            tracemalloc.stop()
    t.figures["huge_rows"] = rows
    t.figures["huge_peak_bytes"] = int(peak)
    bound = MEMORY_PER_CHUNK_ROW * chunk
    if peak > bound:
        t.add("memory", 1)
        t.notes.append(f"huge batch: peak {peak} bytes over the bound {bound} ({chunk}-row chunks)")


def stress_one(name: str, spec: dict, brdf, pairs: int = PAIRS, seed: int = 0, huge_rows: int = HUGE_ROWS,
               chunk_rows: int = CHUNK_ROWS) -> ModelStress:
    """The stress report of one BRDF (built from ``spec``). Each check runs on its own:
    an exception is counted (``errors``), noted, and the next check runs."""
    t = ModelStress(name, spec)
    rng = np.random.default_rng(seed)
    checks = [("adversarial", lambda: check_adversarial(t, brdf)),
              ("pairs", lambda: check_pairs(t, brdf, rng, pairs)),
              ("sampling", lambda: check_sampling(t, brdf, rng, pairs)),
              ("albedo", lambda: check_albedo(t, brdf, seed))]
    if huge_rows > 0:
        checks.append(("huge", lambda: check_huge(t, brdf, rng, huge_rows, chunk_rows)))
    for label, check in checks:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                check()
            except Exception as e:  # a crash is a defect, reported; the other checks still run
                t.add("errors", 1)
                t.notes.append(f"{label}: {type(e).__name__}: {e}")
        if caught:
            t.add("warnings", len(caught))
            first = caught[0]
            t.notes.append(f"{label}: {len(caught)} warnings, first: {first.category.__name__}: {first.message}")
    return t


# -- what to stress ----------------------------------------------------------------------
#: base specs of models whose defaults alone do not build or lack an index
BASES = {
    "microfacet": {"alpha": 0.3, "eta": 1.5, "k": 0.0},
    "cook-torrance": {"eta": 1.5, "k": 0.0},
    "blinn-torrance-sparrow": {"eta": 1.5, "k": 0.0},
    "sum": {"terms": [{"model": "lambert", "albedo": 0.5},
                      {"model": "microfacet", "alpha": 0.2, "eta": 1.5, "k": 0.0}]},
}
#: extra corners the lo/hi corners cannot express (anisotropy, several slopes)
EXTRA = {
    "microfacet": ({"alpha_u": 1e-4, "alpha_v": 1.0, "eta": 1.5, "k": 100.0},),
    "ward": ({"alpha_x": 1.0, "alpha_y": 1e-4},),
    "ashikhmin-shirley": ({"nu": 0.0, "nv": 1e6},),
    "cook-torrance": ({"m": [1e-4, 1.0], "weights": [0.5, 0.5], "eta": 1.5, "k": 100.0},
                      {"ks": 0.0, "ka": 1.0, "rho": 1.0, "m": [1.0], "eta": 1.0, "k": 0.0}),
}
#: a small bake: the representation under test is the table, not its resolution
TABLE_SHAPE = [16, 16, 32]
#: the shipped neural fits (``nbrdf``) stressed by default, one specular and one diffuse
NBRDF_MATERIALS = ("chrome", "white-diffuse-bball")


def _ends(p: dict, end: int):
    """The value of parameter ``p`` (as ``list_models`` describes it) at one end of its range."""
    x = p["range"][end]
    if p["kind"] in ("floats", "ints"):
        return [x]
    return x


def _analytic_specs(m: dict) -> list[tuple[str, dict]]:
    """The default spec, the corners with every ranged parameter at its low / high end and
    a mixed one (reflectances high, the rest low), for each choice of a choice parameter,
    a spectral spec and the :data:`EXTRA` corners."""
    name = m["model"]
    params = [p for p in m["parameters"] if p["name"] != "wavelengths"]
    base = {"model": name, **BASES.get(name, {})}
    ranged = [p for p in params if "range" in p and p["range"][0] is not None
              and (p["name"] in base or p["default"] is not None)]
    choices = [p for p in params if p["kind"] == "choice"]
    out = [("default", base)]
    for p in choices or [None]:
        for c in (p["choices"] if p else [None]):
            # lo / hi: every ranged parameter at its low / high end; mixed: those of range
            # [0, 1] (reflectances, weights) at 1 and the others (roughness, exponents,
            # indices) low, so that the roughness ends are not multiplied by 0
            for label, ends in (("lo", (0, 0)), ("hi", (1, 1)), ("mixed", (0, 1))):
                spec = dict(base)
                if p is not None:
                    spec[p["name"]] = c
                for q in ranged:  # each end the model accepts together with those before it
                    trial = {**spec, q["name"]: _ends(q, ends[list(q["range"]) == [0.0, 1.0]])}
                    if _builds(trial):
                        spec = trial
                out.append((f"{label}" + (f"-{c}" if c else ""), spec))
    out.append(("spectral", {**base, "wavelengths": [360.0, 595.0, 830.0]}))
    for i, extra in enumerate(EXTRA.get(name, ())):
        spec = {k: v for k, v in base.items() if not (name == "microfacet" and k == "alpha")}
        out.append((f"corner{i}", {**spec, **extra}))
    seen, unique = set(), []
    for label, spec in out:  # a model without ranged parameters has one corner: its default
        key = json.dumps(spec, sort_keys=True)
        if key not in seen:
            seen.add(key)
            unique.append((label, spec))
    return unique


def _builds(spec: dict) -> bool:
    """Whether an analytic spec is accepted (models check constraints across parameters,
    such as ka + ks <= 1, that the per-parameter ranges do not state)."""
    from brdf import models

    try:
        models.from_spec(spec)
        return True
    except ValueError:
        return False


_ONNX_PLACEHOLDER = "onnx-export-of-nbrdf:"
#: an RGL file written by brdf.tabulate.rgl.write from the named source of _RGL_SOURCES, at
#: small resolutions (its round-trip error is not what the stress run checks)
_RGL_PLACEHOLDER = "rgl-file-of:"
_RGL_SOURCES = {
    "ggx-cu": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Cu"},
    "ggx-aniso": {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"},
}
_RGL_RES = dict(theta_i=6, ndf_res=32, vndf_res=24, res=12, max_error=1.0)
_GGX = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "eta": 1.5, "k": 0.0}
#: the representations built in this layer, by model name: (label, spec) each
REPRESENTATIONS = {
    "table": (
        ("ggx-0.3", {"model": "table", "shape": TABLE_SHAPE, "source": _GGX}),
        ("ggx-0.3-nearest", {"model": "table", "shape": TABLE_SHAPE, "source": _GGX, "interpolation": "nearest"}),
        ("sharp", {"model": "table", "shape": [8, 8, 16], "source": {"model": "microfacet", "alpha": 1e-4,
                                                                     "eta": 1.0, "k": 0.0}}),
        ("chrome", {"model": "table", "shape": TABLE_SHAPE, "source": {"model": "nbrdf", "material": "chrome"}}),
        # the anisotropic (4D) table, both folds and both lookups
        ("4d-ggx-aniso", {"model": "table", "shape": [16, 8, 16, 32], "symmetry": "orthotropic",
                          "source": {"model": "microfacet", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"}}),
        ("4d-ward-general-nearest", {"model": "table", "shape": [8, 8, 8, 16], "symmetry": "general",
                                     "interpolation": "nearest", "source": {"model": "ward", "alpha_x": 0.05,
                                                                            "alpha_y": 0.3}}),
    ),
    "nbrdf": tuple((x, {"model": "nbrdf", "material": x}) for x in NBRDF_MATERIALS),
    # the shipped chrome fit exported to ONNX (the path is replaced by a temporary file)
    "neural": (("onnx-chrome", {"model": "neural", "path": _ONNX_PLACEHOLDER + "chrome"}),),
    # RGL .bsdf files, isotropic and anisotropic (the paths are replaced by temporary files)
    "rgl": tuple((x, {"model": "rgl", "path": _RGL_PLACEHOLDER + x}) for x in _RGL_SOURCES),
    # the chooser resolves to one of the representations above (or the exact model); a
    # small budget search: the corners of its parameters would be searches of bakes and fits
    "auto": (("ggx-0.3", {"model": "auto", "source": _GGX, "max_error": 0.05, "pairs": 4096}),),
}


def default_specs() -> list[tuple[str, dict]]:
    """(name, spec) of every model in the registry: analytic models at their parameter
    corners (:func:`_analytic_specs`) and the representations of :data:`REPRESENTATIONS`
    (small tables baked from an analytic and a measured source, linear and nearest lookup,
    the shipped neural fits, one of them as ONNX, a chooser's pick)."""
    from brdf import models

    out = []
    for m in models.list_models():
        name = m["model"]
        if name in REPRESENTATIONS:
            out += [(f"{name}:{label}", spec) for label, spec in REPRESENTATIONS[name]]
        else:  # a spec that does not build is listed as skipped, with the reason
            out += [(f"{name}:{label}", spec) for label, spec in _analytic_specs(m)]
    return out


def _resolve_placeholder(spec: dict, folder: str) -> dict:
    path = spec.get("path")
    if isinstance(path, str) and path.startswith(_RGL_PLACEHOLDER):
        from .rgl import write

        name = path[len(_RGL_PLACEHOLDER):]
        out = os.path.join(folder, f"{name}.bsdf")
        if not os.path.exists(out):
            write.write(_RGL_SOURCES[name], out, **_RGL_RES)
        return {**spec, "path": out}
    if not (isinstance(path, str) and path.startswith(_ONNX_PLACEHOLDER)):
        return spec
    from .neural import nbrdf, onnx_export

    material = path[len(_ONNX_PLACEHOLDER):]
    out = os.path.join(folder, f"{material}.onnx")
    if not os.path.exists(out):
        onnx_export.write(out, nbrdf.load_weights(material), {"source": {"model": "nbrdf", "material": material}})
    return {**spec, "path": out}


def run_stress(specs: list | None = None, pairs: int = PAIRS, seed: int = 0, *, names: list | None = None,
               huge_rows: int | None = None, chunk_rows: int = CHUNK_ROWS, progress=None) -> StressReport:
    """Stress every BRDF of ``specs`` (model specs, dicts), or with None every model of the
    registry (:func:`default_specs`).

    ``pairs``: random pairs and samples per view; ``names``: a label per spec; ``huge_rows``:
    rows of the chunked huge batch (default :data:`HUGE_ROWS`; in a default run only the
    first BRDF of each class runs it: the huge batch checks that a class answers a batch
    chunk by chunk in bounded memory, which its parameters do not change); ``progress(name)`` is called before
    each BRDF. A spec that does not build is listed under ``skipped`` with the reason.
    """
    from brdf import models

    pairs = int(pairs)
    if pairs < 1:
        raise ValueError(f"pairs: expected a positive number, got {pairs}")
    default = specs is None
    if default:
        named = default_specs()
    else:
        if names is not None and len(names) != len(specs):
            raise ValueError("names: one name per spec")
        named = [(names[i] if names else f"{s.get('model', '?') if isinstance(s, dict) else '?'}:{i}", s)
                 for i, s in enumerate(specs)]
    huge = HUGE_ROWS if huge_rows is None else int(huge_rows)
    settings = {"pairs": pairs, "seed": seed, "views": [list(v) for v in VIEWS], "quad_nodes": list(QUAD_NODES),
                "quad_tol": QUAD_TOL, "albedo_samples": ALBEDO_SAMPLES, "mc_sigmas": MC_SIGMAS,
                "sample_rtol": SAMPLE_RTOL, "weight_atol": WEIGHT_ATOL, "reciprocity_rtol": RECIPROCITY_RTOL,
                "reciprocity_rtol_by_model": dict(RECIPROCITY_RTOL_BY_MODEL), "huge_rows": huge,
                "chunk_rows": chunk_rows, "memory_per_chunk_row": MEMORY_PER_CHUNK_ROW,
                "huge_batch": "first BRDF of each class" if default else "every BRDF"}
    report = StressReport([], settings)
    seen = set()
    with tempfile.TemporaryDirectory(prefix="brdf-stress-") as folder:
        for name, spec in named:
            if progress is not None:
                progress(name)
            try:
                built = _resolve_placeholder(spec, folder) if isinstance(spec, dict) else spec
                brdf = models.from_spec(built)
            except (ValueError, ImportError, OSError) as e:
                report.skipped.append({"name": name, "spec": spec, "reason": f"{type(e).__name__}: {e}"})
                continue
            kind = type(brdf)  # "auto" resolves to another representation: one huge batch per kind
            rows = huge if (not default or kind not in seen) else 0
            seen.add(kind)
            report.models.append(stress_one(name, spec, brdf, pairs, seed, rows, chunk_rows))
            del brdf
    return report


# -- the command -------------------------------------------------------------------------
def _sources_to_specs(sources: list[str]) -> tuple[list[str], list[dict]]:
    """(names, specs) of the SOURCEs, resolved as ``brdf bake`` resolves them (plus ``.onnx``
    files); a bad source raises :class:`~brdf.tabulate.cli.UsageError`."""
    from brdf import models

    from .cli import UsageError, expand_source

    names, specs = [], []
    for source in sources:
        try:
            if source.lower().endswith(".onnx"):
                if not os.path.isfile(source):
                    raise ValueError(f"{source}: no such file")
                jobs = [(os.path.splitext(os.path.basename(source))[0], {"model": "neural", "path": source})]
            else:
                jobs = [(j.id, j.spec if j.spec is not None else {"model": "table", "path": j.path})
                        for j in expand_source(source)]
            for material_id, spec in jobs:
                models.from_spec(spec)  # a spec that does not build is bad input, not a defect
                names.append(material_id)
                specs.append(spec)
        except (ValueError, OSError) as e:
            raise UsageError(str(e).splitlines()[0] if str(e) else f"{source}: cannot be read") from None
    return names, specs


def write_atomically(path: str, text: str) -> None:
    """Write the report ``text`` to ``path`` atomically, readable by all (a report)."""
    write_text_atomically(path, text, mode=0o644)


def run_command(args) -> int:
    """``brdf stress [SOURCE...] [--json] [--out FILE]``: exit 1 on any defect, 0 when clean."""
    from .cli import UsageError

    if args.pairs < 1:
        raise UsageError(f"--pairs: expected a positive number, got {args.pairs}")
    if args.huge_rows < 0:
        raise UsageError(f"--huge-rows: expected a number >= 0, got {args.huge_rows}")
    if args.out is not None:
        folder = os.path.dirname(os.path.abspath(args.out))
        if not os.path.isdir(folder):
            raise UsageError(f"--out: no such folder {folder}")
    specs = names = None
    if args.sources:
        names, specs = _sources_to_specs(args.sources)
    start = time.monotonic()
    report = run_stress(specs, pairs=args.pairs, seed=args.seed, names=names, huge_rows=args.huge_rows,
                        progress=(lambda n: print(f"stress: {n}", file=sys.stderr)) if args.verbose else None)
    text = report.to_json() if args.json else report.to_markdown()
    if args.out is not None:
        try:
            write_atomically(args.out, text)
        except OSError as e:
            raise UsageError(f"--out: cannot write {args.out}: {e.strerror or e}") from None
    else:
        sys.stdout.write(text)
    print(f"stress: {report.defects} defects in {len(report.models)} BRDFs "
          f"({time.monotonic() - start:.0f} s)", file=sys.stderr)
    return 1 if report.defects or report.skipped else 0


def add_command(sub: argparse._SubParsersAction) -> None:
    """Register ``brdf stress`` on the ``brdf`` subcommands."""
    p = sub.add_parser("stress", help="run the adversarial suite on models and representations",
                       description="Stress every model of the registry (or the SOURCEs given) with "
                                   "adversarial input; exit 1 on any defect.")
    p.add_argument("sources", nargs="*", metavar="SOURCE",
                   help=".json material(s), .binary/.exr table, .onnx fit, or material id")
    p.add_argument("--json", action="store_true", help="print the report as JSON instead of markdown")
    p.add_argument("--out", metavar="FILE", help="write the report to FILE (atomically) instead of stdout")
    p.add_argument("--pairs", type=int, default=PAIRS, metavar="N", help="random pairs and samples per view")
    p.add_argument("--huge-rows", dest="huge_rows", type=int, default=HUGE_ROWS, metavar="N",
                   help="rows of the chunked huge batch (0: none)")
    p.add_argument("--seed", type=int, default=0, metavar="S")
    p.add_argument("-v", "--verbose", action="store_true", help="name each BRDF as it starts")
    p.set_defaults(func=run_command)

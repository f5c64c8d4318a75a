"""Analytic fits: a diffuse term plus one to four specular lobes of a classic model, fitted
to any source (a measured table, a neural fit, another model), the cheapest rung of the
representation ladder.

This is the experiment of Ngan, Durand & Matusik (2005), "Experimental Analysis of BRDF
Models" (EGSR), who fitted Ward, Blinn-Phong, Cook-Torrance, Ashikhmin-Shirley and others,
with one and two lobes, to the MERL measurements. Here:

* the fitted spec is ``{"model": "sum", "terms": [lambert, lobe, ...], "scales": [...]}``
  (:mod:`brdf.models.analytic.sum`): a Lambertian albedo (one value per channel) plus
  ``lobes`` lobes of the chosen model, each with a colour scale (one per channel) and its
  shape parameters -- ``microfacet`` (GGX, Smith G): alpha and a dielectric index eta;
  ``cook-torrance`` (Beckmann, V-cavity G): slope m and eta; ``blinn-torrance-sparrow``
  (its Gaussian D): width m and eta; ``ward``: an isotropic alpha; ``ashikhmin-shirley``
  (its specular term, rd = 0): the exponent n = nu = nv and Schlick's F0. The index eta
  (k = 0) and F0 only shape the Fresnel rise towards grazing, as Ngan et al.'s fitted F0
  does; the colour and magnitude come from the scale. Like Ngan et al., every model gets
  the same Lambertian diffuse term (Ashikhmin-Shirley's own coupled diffuse term, whose
  lobe magnitude is tied to F0 <= 1, fitted mirror-like MERL materials far worse). A
  one-lobe ``ward`` fit is written as a ``ward`` spec when its values are in its ranges.
* residuals (the same weighting as the project's error E,
  :func:`brdf.tabulate.metrics.projected_rmse`): r = sqrt(w) (f' - f) cos theta_i
  cos theta_o / R per pair and channel, R the RMS of the weighted reference, over pairs
  whose wo is uniform on the hemisphere and whose wi is drawn from a defensive mixture
  (half uniform, half GGX lobes of alpha 0.004, 0.02, 0.08 and 0.3 about the mirror
  direction);
  w = (1 / 2 pi) / q(wi | wo) makes mean(r^2) an unbiased estimate of the channel-wise
  E^2 that resolves sharp peaks far better than uniform pairs would. Not a log-space fit.
* optimiser: :func:`scipy.optimize.least_squares` (trust region reflective, the ``fit``
  extra) with a robust loss (``soft_l1`` by default, scale 1, i.e. residuals beyond the
  reference's RMS count linearly), on transformed parameters kept in range by bounds:
  log for albedo, scales, roughnesses and exponents, log(eta - 1) for the index. The
  Jacobian is exact for the colour parameters and a forward difference of the one lobe
  concerned for the others. Each of ``starts`` starts (deterministic from ``seed``: the
  first a fixed spread of roughnesses, the others drawn log-uniformly) sets its colours
  by non-negative least squares for its shapes and is optimised for a few evaluations;
  the one with the lowest loss then goes on to convergence and is kept.
* the stated error E is measured by :func:`brdf.tabulate.metrics.projected_rmse` on
  ``error_pairs`` uniform pairs from a seed stream other than the fitting pairs'
  (:func:`fit_seed_sequence`, :func:`error_seed`), on the spec as written (rounded).

>>> fit = fit_analytic({"model": "nbrdf", "material": "chrome"}, "microfacet", lobes=2)
>>> fit.error, fit.spec["model"]          # E on 2^20 independent pairs, "sum"
>>> fit.save("chrome-ggx2.json")          # the spec with its "fit" block
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from brdf import models
from brdf.models import warps

from . import metrics
from .files import write_text_atomically

MODELS = ("microfacet", "cook-torrance", "blinn-torrance-sparrow", "ward", "ashikhmin-shirley")
MAX_LOBES = 4
#: fitting pairs, error pairs and starts by default
PAIRS = 1 << 16
ERROR_PAIRS = metrics.DEFAULT_PAIRS
STARTS = 4
LOSSES = ("soft_l1", "linear", "huber", "cauchy", "arctan")
#: what the residuals are (stored in the spec's metadata)
RESIDUALS = ("cosine-weighted values per channel, relative to the reference's RMS, on importance-"
             "weighted pairs (wo uniform, wi from half uniform, half GGX lobes about the mirror)")
#: seed-stream tags: fitting pairs, starts and the error's pairs never share a stream
_FIT_STREAM, _START_STREAM, _ERROR_STREAM = 0xF17, 0x57A, 0xE77
#: the GGX roughnesses of the fitting pairs' importance mixture
_MIXTURE_ALPHAS = (0.004, 0.02, 0.08, 0.3)
#: optimiser evaluations of the best start in all, and of every start while scouting
_MAX_NFEV = 60
_SCOUT_NFEV = 15
_LOG_FLOOR = math.log(1e-6)
#: least initial colour: a lobe started at the bound would have no gradient in its shape
_INIT_FLOOR = 1e-2
#: significant digits of the parameters written to the spec
_DIGITS = 6


# -- seeds and pairs ---------------------------------------------------------------------
def fit_seed_sequence(seed: int) -> np.random.SeedSequence:
    """The seed sequence of the fitting pairs of ``seed``."""
    return np.random.SeedSequence([int(seed), _FIT_STREAM])


def error_seed(seed: int) -> int:
    """The seed given to :func:`brdf.tabulate.metrics.projected_rmse` for the stated E: drawn
    from its own stream, so its pairs are independent of the fitting pairs."""
    return int(np.random.SeedSequence([int(seed), _ERROR_STREAM]).generate_state(1, np.uint64)[0])


def fitting_pairs(n: int, seed: int = 0):
    """(wi, wo, w): ``n`` fitting pairs and their importance weights (1/2pi) / q(wi | wo)."""
    rng = np.random.default_rng(fit_seed_sequence(seed))
    u = rng.random((n, 6))
    u[:, :2] = 1.0 - u[:, :2]  # z in (0, 1]
    wo = warps.sample_uniform_hemisphere(u[:, :2])
    wi = warps.sample_uniform_hemisphere(1.0 - u[:, 2:4])
    lobes = [models.from_spec({"model": "microfacet", "alpha": a, "eta": 1.5, "k": 0.0})
             for a in _MIXTURE_ALPHAS]
    pick = np.minimum((u[:, 4] * 2 * len(lobes)).astype(int), 2 * len(lobes) - 1)  # >= len: uniform
    for j, lobe in enumerate(lobes):
        rows = np.flatnonzero(pick == j)
        if len(rows):
            s = lobe.sample(wo[rows], np.column_stack([u[rows, 5], u[rows, 2:4]]))
            ok = (s.pdf > 0) & (s.wi[:, 2] > 1e-9)
            wi[rows[ok]] = s.wi[ok]  # a failed draw keeps its uniform direction
    q = 0.5 / (2 * np.pi) + sum(lobe.pdf(wi, wo) for lobe in lobes) * (0.5 / len(lobes))
    return wi, wo, (1.0 / (2 * np.pi)) / q


# -- the lobe families -------------------------------------------------------------------
class _Family:
    """Shape parameters of one lobe: names, transform, bounds, the unit-scale spec."""

    shape_names: tuple[str, ...] = ()

    def to_x(self, values) -> list[float]:
        raise NotImplementedError

    def from_x(self, x) -> list[float]:
        raise NotImplementedError

    def bounds(self):
        raise NotImplementedError

    def guess(self, roughness: float, rng) -> list[float]:
        raise NotImplementedError

    def spec(self, values) -> dict:
        raise NotImplementedError


class _Roughness(_Family):
    """A roughness (log) and a dielectric index (log(eta - 1)) shaping the Fresnel term."""

    shape_names = ("roughness", "eta")

    def __init__(self, make_spec, lo=1e-3, hi=1.0):
        self._make, self._lo, self._hi = make_spec, lo, hi

    def to_x(self, values):
        return [math.log(values[0]), math.log(values[1] - 1.0)]

    def from_x(self, x):
        return [math.exp(x[0]), 1.0 + math.exp(x[1])]

    def bounds(self):
        return [math.log(self._lo), math.log(0.01)], [math.log(self._hi), math.log(99.0)]

    def guess(self, roughness, rng):
        eta = 1.5 if rng is None else 1.0 + math.exp(rng.uniform(math.log(0.1), math.log(20.0)))
        return [min(max(roughness, self._lo * 1.01), self._hi * 0.99), eta]

    def spec(self, values):
        return self._make(*values)


class _Ward(_Family):
    shape_names = ("alpha",)

    def to_x(self, values):
        return [math.log(values[0])]

    def from_x(self, x):
        return [math.exp(x[0])]

    def bounds(self):
        return [math.log(1e-3)], [0.0]

    def guess(self, roughness, rng):
        return [min(max(roughness, 1.01e-3), 0.99)]

    def spec(self, values):
        a = values[0]
        return {"model": "ward", "rho_d": 0.0, "rho_s": 1.0, "alpha_x": a, "alpha_y": a}


def _rounded(obj):
    """``obj`` (a spec) with every float rounded to :data:`_DIGITS` significant digits."""
    if isinstance(obj, float):
        return float(f"{obj:.{_DIGITS}g}")
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v) for v in obj]
    return obj


FAMILIES = {
    "microfacet": _Roughness(lambda a, eta: {"model": "microfacet", "distribution": "ggx", "alpha": a,
                                             "eta": eta, "k": 0.0}),
    "cook-torrance": _Roughness(lambda m, eta: {"model": "cook-torrance", "ks": 1.0, "ka": 0.0, "rho": 0.0,
                                                "m": [m], "weights": [1.0], "eta": eta, "k": 0.0}),
    "blinn-torrance-sparrow": _Roughness(
        lambda m, eta: {"model": "blinn-torrance-sparrow", "distribution": "gaussian", "m": m, "ks": 1.0,
                        "kd": 0.0, "eta": eta, "k": 0.0}),
    "ward": _Ward(),
}

#: Ashikhmin-Shirley exponents: n in [0.1, 1e5], fitted as log n; roughness a ~ n = 2/a^2 - 2
_AS_N = (0.1, 1e5)


class _AshikhminShirley(_Family):
    """The Ashikhmin-Shirley specular lobe (rd = 0): log n (nu = nv) and log F0 (Schlick)."""

    shape_names = ("n", "f0")

    def to_x(self, values):
        return [math.log(values[0]), math.log(values[1])]

    def from_x(self, x):
        return [math.exp(x[0]), math.exp(x[1])]

    def bounds(self):
        return [math.log(_AS_N[0]), math.log(1e-3)], [math.log(_AS_N[1]), 0.0]

    def guess(self, roughness, rng):
        n = float(np.clip(2.0 / roughness ** 2 - 2.0, _AS_N[0] * 1.01, _AS_N[1] * 0.99))
        f0 = 0.05 if rng is None else math.exp(rng.uniform(math.log(0.01), math.log(0.5)))
        return [n, f0]

    def spec(self, values):
        n, f0 = values
        return {"model": "ashikhmin-shirley", "rd": 0.0, "rs": f0, "nu": n, "nv": n}


FAMILIES["ashikhmin-shirley"] = _AshikhminShirley()


# -- the parameter blocks of a fit --------------------------------------------------------
class _Block:
    """Parameters x of one term and its values (N, C) on the fitting pairs."""

    def __init__(self, lo, hi):
        self.lo, self.hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        self.n = len(self.lo)

    def value(self, x) -> np.ndarray:
        raise NotImplementedError

    def derivatives(self, x, value) -> list[np.ndarray]:
        raise NotImplementedError

    def term(self, x) -> tuple[dict, list | float]:
        raise NotImplementedError


class _Diffuse(_Block):
    """Lambert: x = log albedo per channel."""

    def __init__(self, channels, count):
        super().__init__([_LOG_FLOOR] * channels, [0.0] * channels)
        self.channels, self.count = channels, count

    def value(self, x):
        return np.broadcast_to(np.exp(x) / np.pi, (self.count, self.channels))

    def derivatives(self, x, value):
        out = []
        for c in range(self.channels):
            d = np.zeros((self.count, self.channels))
            d[:, c] = math.exp(x[c]) / np.pi
            out.append(d)
        return out

    def term(self, x):
        return {"model": "lambert", "albedo": [math.exp(v) for v in x]}, 1.0


class _Model:
    """Evaluates lobe specs on the fitting pairs."""

    def __init__(self, wi, wo):
        self.wi, self.wo = wi, wo

    def eval_grey(self, spec):
        """(N, 1) values of a spec whose channels are all equal, evaluated at one wavelength."""
        return models.from_spec({**spec, "wavelengths": [550.0]}).eval(self.wi, self.wo)


def _fd_step(x, k, hi):
    h = 1e-6 * max(1.0, abs(x[k]))
    return -h if x[k] + h > hi[k] else h


class _Lobe(_Block):
    """A lobe of a family: x = (log scale per channel, shape in the family's transform)."""

    def __init__(self, family: _Family, model: _Model, channels):
        lo, hi = family.bounds()
        super().__init__([_LOG_FLOOR] * channels + lo, [math.log(1e4)] * channels + hi)
        self.family, self.model, self.channels = family, model, channels
        self._cache: tuple[bytes, np.ndarray] | None = None

    def _eval(self, shape_x) -> np.ndarray:
        # the lobe at scale 1 is grey (a real index the same in every channel): one channel
        # evaluated, (N, 1), broadcast by the scale
        return self.model.eval_grey(self.family.spec(self.family.from_x(shape_x)))

    def basis(self, shape_x) -> np.ndarray:
        key = np.asarray(shape_x, dtype=float).tobytes()
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, self._eval(shape_x))
        return self._cache[1]

    def value(self, x):
        return np.exp(x[:self.channels]) * self.basis(x[self.channels:])

    def derivatives(self, x, value):
        out = []
        for c in range(self.channels):
            d = np.zeros_like(value)
            d[:, c] = value[:, c]
            out.append(d)
        scale = np.exp(x[:self.channels])[None, :]
        shape = np.array(x[self.channels:], dtype=float)
        g0 = self.basis(shape)
        for k in range(len(shape)):
            step = _fd_step(shape, k, self.hi[self.channels:])
            moved = shape.copy()
            moved[k] += step
            out.append(scale * ((self._eval(moved) - g0) / step))
        return out

    def term(self, x):
        scale = [math.exp(v) for v in x[:self.channels]]
        return self.family.spec(self.family.from_x(x[self.channels:])), scale


# -- the fit -----------------------------------------------------------------------------
@dataclass(frozen=True)
class AnalyticFit:
    """The result of :func:`fit_analytic`.

    ``spec`` is an ordinary spec (``models.from_spec`` builds it); ``error`` the project's
    E of that spec against the source on ``error_pairs`` independent pairs; ``fit_loss``
    the optimiser's mean robust loss per residual on the fitting pairs (for
    ``loss="linear"``, the channel-wise E^2 there); ``seconds`` the time of the fit (starts
    and optimisation, not the error measurement); ``starts`` the number of starts, and
    ``start_losses`` the final loss of each.
    """

    spec: dict
    error: float
    fit_loss: float
    seconds: float
    starts: int
    model: str = ""
    lobes: int = 1
    start_losses: tuple = ()
    source: dict = field(default_factory=dict)
    pairs: int = 0
    error_pairs: int = 0
    seed: int = 0
    loss: str = "soft_l1"
    error_seconds: float = 0.0

    @property
    def metadata(self) -> dict:
        """The ``"fit"`` block stored beside the spec (ignored by ``models.from_spec``)."""
        return {
            "source": self.source, "model": self.model, "lobes": self.lobes,
            "error": self.error, "metric": metrics.METRIC_NAME, "error_pairs": self.error_pairs,
            "error_seed": error_seed(self.seed), "pairs": self.pairs, "seed": self.seed,
            "loss": self.loss, "residuals": RESIDUALS, "fit_loss": self.fit_loss,
            "starts": self.starts, "seconds": round(self.seconds, 3),
            "method": "scipy.optimize.least_squares (trf), after Ngan, Durand & Matusik 2005",
        }

    def document(self) -> dict:
        """The spec with its ``"fit"`` metadata block: what :meth:`save` writes."""
        return {**self.spec, "fit": self.metadata}

    def brdf(self):
        return models.from_spec(self.spec)

    def save(self, path) -> None:
        """Write :meth:`document` as JSON, atomically (a temporary file renamed into place)."""
        write_text_atomically(path, json.dumps(self.document(), indent=2) + "\n", mode=0o644)


def _wavelengths(brdf):
    w = getattr(brdf, "wavelengths", None)
    if w is None and isinstance(getattr(brdf, "spec", None), dict):
        w = brdf.spec.get("wavelengths")
    if w is None:
        if brdf.channels != 3:
            raise ValueError(f"source: {brdf.channels} channels but no wavelengths to fit them with")
        return None
    w = [float(x) for x in np.atleast_1d(w)]
    if len(w) != brdf.channels:
        raise ValueError(f"source: {len(w)} wavelengths for {brdf.channels} channels")
    return w


def _blocks(model, lobes, evaluator, channels, count):
    return [_Diffuse(channels, count)] + [_Lobe(FAMILIES[model], evaluator, channels) for _ in range(lobes)]


def _start_roughness(lobes, k, rng):
    if k == 0:  # a fixed spread: 0.1 for one lobe, 0.03 .. 0.4 for several
        return [0.1] if lobes == 1 else list(np.geomspace(0.03, 0.4, lobes))
    return sorted(float(np.exp(rng.uniform(math.log(0.003), math.log(0.6)))) for _ in range(lobes))


def _colours_by_nnls(bases, target, sw):
    """Per channel, non-negative c minimising |sw (sum_j c_j basis_j - target)|."""
    from scipy.optimize import nnls

    out = np.zeros((len(bases), target.shape[1]))
    for c in range(target.shape[1]):
        a = np.column_stack([b[:, c] * sw for b in bases])
        out[:, c] = nnls(a, target[:, c] * sw)[0]
    return out


def _initial_x(blocks, model, lobes, k, rng, target, sw, evaluator, channels, count):
    rough = _start_roughness(lobes, k, rng)
    fam = FAMILIES[model]
    shapes = [fam.to_x(fam.guess(a, None if k == 0 else rng)) for a in rough]
    bases = [np.full((count, channels), 1.0 / np.pi)]
    bases += [np.broadcast_to(b.basis(s), (count, channels)) for b, s in zip(blocks[1:], shapes)]
    colours = _colours_by_nnls(bases, target, sw)
    x = list(np.log(np.clip(colours[0], _INIT_FLOOR, 1.0)))
    for j, s in enumerate(shapes):
        x += list(np.log(np.clip(colours[j + 1], _INIT_FLOOR, 1e4))) + list(s)
    return np.array(x)


def _assemble(model, lobes, blocks, x, channels, wavelengths) -> dict:
    """The spec of parameters ``x``: a sum, or the model's own spec where that says it exactly."""
    terms, scales, at = [], [], 0
    parts = []
    for b in blocks:
        xb = list(x[at:at + b.n])
        at += b.n
        parts.append(xb)
        t, s = b.term(xb)
        terms.append(t)
        scales.append(s)
    # lobes sharpest first (smallest roughness; largest exponent)
    sign = -1.0 if model == "ashikhmin-shirley" else 1.0
    lobe_terms = sorted(zip(terms[1:], scales[1:], parts[1:]), key=lambda t: sign * t[2][channels])
    if model == "ward" and lobes == 1 and max(lobe_terms[0][1]) <= 1.0:
        t, s, _ = lobe_terms[0]
        spec = {"model": "ward", "rho_d": terms[0]["albedo"], "rho_s": s,
                "alpha_x": t["alpha_x"], "alpha_y": t["alpha_y"]}
    else:
        spec = {"model": "sum", "terms": [terms[0]] + [t for t, _, _ in lobe_terms],
                "scales": [1.0] + [s for _, s, _ in lobe_terms]}
    spec = _rounded(spec)
    if wavelengths is not None:
        spec["wavelengths"] = list(wavelengths)
    return spec


def fit_analytic(source, model: str, lobes: int = 1, seed: int = 0, pairs: int = PAIRS,
                 error_pairs: int = ERROR_PAIRS, starts: int = STARTS, loss: str = "soft_l1",
                 max_nfev: int = _MAX_NFEV) -> AnalyticFit:
    """Fit a diffuse term plus ``lobes`` lobes of ``model`` to ``source`` (see the module
    docstring for the form, the residuals, the optimiser and how E is measured).

    Parameters
    ----------
    source : a BRDF, a spec (dict or JSON text) or a table file path
        (:func:`brdf.tabulate.neural.fit.resolve_source`)
    model : one of :data:`MODELS`
    lobes : 1 to :data:`MAX_LOBES` specular lobes
    seed : seeds the fitting pairs, the starts and (another stream) the error's pairs
    pairs, error_pairs : fitting pairs; pairs of the stated E
    starts : initial guesses; the one with the lowest final loss is kept
    loss : the robust loss of :func:`scipy.optimize.least_squares`

    Raises ``ValueError`` for an unknown model, lobes outside 1..4, a bad source or count.
    """
    from scipy.optimize import least_squares

    from .neural.fit import resolve_source

    if model not in MODELS:
        raise ValueError(f"model: unknown analytic model {model!r} (one of: {', '.join(MODELS)})")
    if isinstance(lobes, bool) or not isinstance(lobes, (int, np.integer)) or not 1 <= lobes <= MAX_LOBES:
        raise ValueError(f"lobes: expected 1 to {MAX_LOBES} lobes, got {lobes!r}")
    for name, v, least in (("pairs", pairs, 256), ("error_pairs", error_pairs, 1), ("starts", starts, 1),
                           ("max_nfev", max_nfev, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            raise ValueError(f"{name}: expected an integer >= {least}, got {v!r}")
    if loss not in LOSSES:
        raise ValueError(f"loss: {loss!r} is not one of {list(LOSSES)}")
    brdf, provenance = resolve_source(source)
    lobes, pairs, error_pairs, starts, seed = int(lobes), int(pairs), int(error_pairs), int(starts), int(seed)
    wavelengths = _wavelengths(brdf)
    channels = brdf.channels
    began = time.perf_counter()

    wi, wo, w = fitting_pairs(pairs, seed)
    target = np.asarray(brdf.eval(wi, wo), dtype=np.float64)
    sw = np.sqrt(w) * wi[:, 2] * wo[:, 2]
    rms = float(np.sqrt(np.mean((target * sw[:, None]) ** 2)))
    if not rms > 0 or not math.isfinite(rms):
        raise ValueError("source: reflects nothing on the fitting pairs (or not finite); nothing to fit")
    weight = (sw / rms)[:, None]
    evaluator = _Model(wi, wo)
    blocks = _blocks(model, lobes, evaluator, channels, pairs)
    lo = np.concatenate([b.lo for b in blocks])
    hi = np.concatenate([b.hi for b in blocks])

    def split(x):
        at = 0
        for b in blocks:
            yield b, x[at:at + b.n]
            at += b.n

    def values(x):
        return [b.value(xb) for b, xb in split(x)]

    def residuals(x):
        f = sum(values(x))
        return ((f - target) * weight).ravel()

    def jacobian(x):
        cols = []
        for (b, xb), v in zip(split(x), values(x)):
            cols += [(d * weight).ravel() for d in b.derivatives(xb, v)]
        return np.column_stack(cols)

    def solve(x0, nfev):
        res = least_squares(residuals, x0, jac=jacobian, bounds=(lo, hi), method="trf", loss=loss,
                            f_scale=1.0, x_scale="jac", max_nfev=nfev, xtol=1e-8, ftol=1e-8,
                            tr_solver="lsmr")
        return 2.0 * float(res.cost) / res.fun.size, res

    # every start is scouted for a few evaluations; the best one goes on to convergence
    rng = np.random.default_rng(np.random.SeedSequence([seed, _START_STREAM]))
    scout = min(max_nfev, _SCOUT_NFEV)
    best, losses = None, []
    for k in range(starts):
        x0 = np.clip(_initial_x(blocks, model, lobes, k, rng, target, sw, evaluator, channels, pairs),
                     lo + 1e-9, hi - 1e-9)
        value, res = solve(x0, scout)
        losses.append(value)
        if best is None or value < best[0]:
            best = (value, res)
    if best[1].status == 0 and max_nfev > scout:  # stopped by the evaluation budget
        best = min(best, solve(best[1].x, max_nfev - scout), key=lambda t: t[0])
    best = (best[0], best[1].x)
    spec = _assemble(model, lobes, blocks, best[1], channels, wavelengths)
    seconds = time.perf_counter() - began
    began = time.perf_counter()
    error = metrics.projected_rmse(models.from_spec(spec), brdf, n=error_pairs, seed=error_seed(seed))
    return AnalyticFit(spec=spec, error=float(error), fit_loss=best[0], seconds=seconds, starts=starts,
                       model=model, lobes=lobes, start_losses=tuple(losses), source=provenance,
                       pairs=pairs, error_pairs=error_pairs, seed=seed, loss=loss,
                       error_seconds=time.perf_counter() - began)


# -- brdf fit-analytic -------------------------------------------------------------------
def _count(text: str, flag: str, least: int, most: int | None = None) -> int:
    from .cli import UsageError

    try:
        value = int(text)
    except (TypeError, ValueError):
        value = None
    if value is None or value < least or (most is not None and value > most):
        span = f"{least} to {most}" if most is not None else f"an integer >= {least}"
        raise UsageError(f"{flag}: expected {span}, got {text!r}")
    return value


def run_command(args) -> int:
    """``brdf fit-analytic SOURCE --model M -o SPEC.json``: fit, then write the spec and its
    ``"fit"`` metadata (atomically)."""
    import sys

    from .cli import UsageError
    from .ladder import resolve_sources

    if args.model not in MODELS:
        raise UsageError(f"--model: unknown analytic model {args.model!r} (one of: {', '.join(MODELS)})")
    lobes = _count(args.lobes, "--lobes", 1, MAX_LOBES)
    seed = _count(args.seed, "--seed", 0)
    starts = _count(args.starts, "--starts", 1, 64)
    pairs = _count(args.pairs, "--pairs", 256)
    error_pairs = _count(args.error_pairs, "--error-pairs", 1)
    if not args.out.lower().endswith(".json"):
        raise UsageError(f"-o/--out: expected a .json file name, got {args.out!r}")
    folder = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(folder):
        raise UsageError(f"-o/--out: no such folder {folder!r}")
    try:
        found = resolve_sources([args.source])
        if len(found) != 1:
            raise ValueError(f"{args.source}: holds {len(found)} materials; fit-analytic takes exactly one")
        fit = fit_analytic(found[0][1], args.model, lobes=lobes, seed=seed, pairs=pairs,
                           error_pairs=error_pairs, starts=starts)
    except ValueError as e:
        raise UsageError(str(e).splitlines()[0] if str(e) else "bad source") from None
    try:
        fit.save(args.out)
    except OSError as e:
        raise UsageError(f"-o/--out: cannot write {args.out}: {e.strerror or e}") from None
    print(f"wrote {args.out}: {args.model} x {lobes} lobe{'s' if lobes > 1 else ''}, "
          f"E = {100 * fit.error:.3f} % ({fit.error_pairs} independent pairs), fit in {fit.seconds:.1f} s",
          file=sys.stderr)
    return 0


def add_command(sub) -> None:
    """Register ``brdf fit-analytic`` on the ``brdf`` subcommands."""
    p = sub.add_parser(
        "fit-analytic", help="fit a diffuse term plus analytic lobes to a source, written as a spec",
        description="Fit Lambert plus N lobes of an analytic model to SOURCE by robust least squares "
                    "(after Ngan, Durand & Matusik 2005); the spec is written with its error E, "
                    "measured on pairs independent of the fitting pairs, in a \"fit\" block.")
    p.add_argument("source", metavar="SOURCE",
                   help="catalog id, .json material, .binary/.exr table, or material id")
    p.add_argument("--model", required=True, metavar="M", help=" | ".join(MODELS))
    p.add_argument("--lobes", default="1", metavar="N", help=f"specular lobes, 1 to {MAX_LOBES} (default 1)")
    p.add_argument("--seed", default="0", metavar="S", help="seed of the pairs and starts (default 0)")
    p.add_argument("--starts", default=str(STARTS), metavar="K", help=f"initial guesses (default {STARTS})")
    p.add_argument("--pairs", default=str(PAIRS), metavar="N", help=f"fitting pairs (default {PAIRS})")
    p.add_argument("--error-pairs", dest="error_pairs", default=str(ERROR_PAIRS), metavar="N",
                   help=f"pairs of the stated error (default {ERROR_PAIRS})")
    p.add_argument("-o", "--out", required=True, metavar="SPEC.json", help="output spec file")
    p.set_defaults(func=run_command)

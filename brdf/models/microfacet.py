"""Microfacet normal distributions as objects, after pbrt-v4's ``TrowbridgeReitzDistribution``.

A :class:`MicrofacetDistribution` holds a distribution's parameters (its id, the roughnesses
``alpha_x`` along the tangent x and ``alpha_y`` along the bitangent y, and its auxiliary
table) and evaluates D, Lambda, G1, the visible-normal density and its sampler over arrays
through the compiled formulas of :mod:`brdf.models.kernels.distributions` (papers and
equations there). The model kernels take the same parameters as :attr:`MicrofacetDistribution.args`.

* ``"ggx"`` and ``"beckmann"``: Smith distributions, anisotropic, with Lambda, G1 and
  visible-normal sampling (Heitz 2014, 2018; Heitz & d'Eon 2014; Jakob 2014).
* ``"trowbridge-reitz"`` (= isotropic GGX), ``"beckmann"``, ``"phong"`` and ``"gaussian"``:
  the half-vector distributions of the classic models (Blinn 1977, Cook & Torrance 1982),
  isotropic with roughness m = ``alpha_x``, sampled from D(h) cos theta_h
  (:meth:`MicrofacetDistribution.sample_normal`).

Directions are (N, 3) unit vectors in the local frame (normal +z), float64.
"""

from __future__ import annotations

import functools

import numpy as np

from .kernels import distributions as _k
from .kernels.special import slope_table

#: distributions with Smith masking and visible-normal sampling (the ``microfacet`` model)
SMITH = ("ggx", "beckmann")
#: every distribution name (half-vector sampling of D cos theta_h: isotropic only)
NAMES = ("ggx", "trowbridge-reitz", "beckmann", "phong", "gaussian")
_DUMMY = np.zeros((1, 1))
_DUMMY.setflags(write=False)


@functools.lru_cache(maxsize=64)
def gaussian_table(m: float) -> np.ndarray:
    """:func:`brdf.models.kernels.distributions.gaussian_table` of width ``m``, read-only, cached."""
    t = _k.gaussian_table(float(m))
    t.setflags(write=False)
    return t


def _directions(w) -> np.ndarray:
    w = np.ascontiguousarray(np.atleast_2d(np.asarray(w, dtype=np.float64)))
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"directions must have shape (N, 3) or (3,), got {w.shape}")
    return w


def _uniforms(u) -> np.ndarray:
    u = np.ascontiguousarray(np.atleast_2d(np.asarray(u, dtype=np.float64)))
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f"u must have shape (N, 2) or (2,), got {u.shape}")
    return u


class MicrofacetDistribution:
    """A microfacet normal distribution: D, Lambda, G1, G, visible normals and their pdf.

    Parameters
    ----------
    name : str
        One of :data:`NAMES`.
    alpha_x, alpha_y : float
        Roughness along the tangent x and the bitangent y (``alpha_y`` defaults to
        ``alpha_x``; the half-vector distributions other than GGX and Beckmann are isotropic).
    """

    def __init__(self, name: str, alpha_x: float, alpha_y: float | None = None):
        if name not in NAMES:
            raise ValueError(f"distribution must be one of {list(NAMES)}, got {name!r}")
        self.name = name
        self.kind = _k.KIND[name]
        self.alpha_x = float(alpha_x)
        self.alpha_y = self.alpha_x if alpha_y is None else float(alpha_y)
        if not (self.alpha_x > 0 and self.alpha_y > 0):
            raise ValueError(f"roughness must be > 0, got {self.alpha_x}, {self.alpha_y}")
        if self.alpha_x != self.alpha_y and name not in SMITH:
            raise ValueError(f"distribution {name!r} is isotropic: alpha_x must equal alpha_y")
        if name == "gaussian":
            self.table = gaussian_table(self.alpha_x)
        elif name == "beckmann":
            self.table = slope_table()
        else:
            self.table = _DUMMY

    @property
    def args(self):
        """``(kind, alpha_x, alpha_y, table)``: the distribution as the model kernels take it."""
        return self.kind, self.alpha_x, self.alpha_y, self.table

    @property
    def C(self) -> float:
        """Normalisation of the Gaussian D = C exp(-(theta_h / m)^2)."""
        if self.name != "gaussian":
            raise AttributeError("C is the normalisation of the gaussian distribution")
        return float(self.table[-1, 2])

    def _smith(self, what):
        if self.name not in SMITH:
            raise ValueError(f"{what} is defined for the Smith distributions {list(SMITH)}, not {self.name!r}")

    def D(self, wm) -> np.ndarray:
        """D(wm) (1/sr), normalised: int D(wm) cos theta_m dwm = 1; 0 where mz <= 0; (N,)."""
        wm = _directions(wm)
        out = np.empty(wm.shape[0])
        _k.D_rows(self.kind, wm, self.alpha_x, self.alpha_y, self.table, out)
        return out

    def Lambda(self, w) -> np.ndarray:
        """Smith Lambda(w); +inf at or below the horizon; (N,)."""
        self._smith("Lambda")
        w = _directions(w)
        out = np.empty(w.shape[0])
        _k.lambda_rows(self.kind, w, self.alpha_x, self.alpha_y, out)
        return out

    def G1(self, w) -> np.ndarray:
        """Smith masking G1(w) = 1 / (1 + Lambda(w)); 0 at or below the horizon; (N,)."""
        self._smith("G1")
        w = _directions(w)
        out = np.empty(w.shape[0])
        _k.g1_rows(self.kind, w, self.alpha_x, self.alpha_y, out)
        return out

    def G(self, wo, wi) -> np.ndarray:
        """Separable masking-shadowing G1(wo) G1(wi)."""
        return self.G1(wo) * self.G1(wi)

    def pdf(self, w, wm) -> np.ndarray:
        """Density of :meth:`sample_wm` in wm: D_w(wm) = G1(w) max(0, w.wm) D(wm) / cos theta; a
        one-row ``w`` broadcasts; (N,)."""
        self._smith("the visible-normal pdf")
        w, wm = _directions(w), _directions(wm)
        if w.shape[0] not in (1, wm.shape[0]):
            raise ValueError(f"w and wm must have the same number of rows, got {w.shape[0]} and {wm.shape[0]}")
        out = np.empty(wm.shape[0])
        _k.visible_pdf_rows(self.kind, w, wm, self.alpha_x, self.alpha_y, self.table, out)
        return out

    def sample_wm(self, w, u) -> np.ndarray:
        """Visible normals wm ~ D_w for w above the horizon and ``u`` (N, 2) in [0, 1); (N, 3)."""
        self._smith("visible-normal sampling")
        w, u = _directions(w), _uniforms(u)
        if w.shape[0] not in (1, u.shape[0]):
            raise ValueError(f"w and u must have the same number of rows, got {w.shape[0]} and {u.shape[0]}")
        out = np.empty((u.shape[0], 3))
        _k.sample_visible_rows(self.kind, w, u, self.alpha_x, self.alpha_y, self.table, out)
        return out

    def sample_normal(self, u) -> np.ndarray:
        """Normals wm with density D(wm) cos theta_m (isotropic), ``u`` (N, 2) in [0, 1); (N, 3)."""
        if self.alpha_x != self.alpha_y:
            raise ValueError("sample_normal draws from isotropic distributions only")
        u = _uniforms(u)
        out = np.empty((u.shape[0], 3))
        _k.sample_normal_rows(self.kind, u, self.alpha_x, self.table, out)
        return out

    def __repr__(self) -> str:
        return f"MicrofacetDistribution({self.name!r}, alpha_x={self.alpha_x}, alpha_y={self.alpha_y})"

"""The one BRDF interface every representation implements.

Conventions (stated once for the whole project)
-----------------------------------------------
* Local shading frame: normal +z, tangent +x, bitangent +y.
* Both directions point away from the surface: ``wi`` towards the light, ``wo``
  towards the viewer.
* ``eval`` returns f_r in 1/sr *without* the cosine factor.
* Directions are ``(N, 3)`` arrays (a single ``(3,)`` broadcasts against the other
  argument); they need not be normalised.
* Below the horizon (cos theta <= 0 on either side) f = 0 and pdf = 0.
* Invalid input -- a zero-length vector, or any NaN/Inf component -- is treated as a
  direction below the horizon: f = 0, pdf = 0, and a sample with pdf 0 and weight 0.
  Nothing ever returns NaN or Inf, and no numpy warning leaks.
* ``sample(wo, u)`` takes ``u`` of shape ``(N, 3)`` in [0, 1): ``u[:, 0]`` chooses a lobe,
  ``u[:, 1:]`` the direction within it, and returns ``Sample(wi, pdf, weight)`` with
  ``weight = f cos(theta_i) / pdf`` (0 where the sample failed).

The base class supplies cosine-weighted hemisphere sampling as the default
``sample``/``pdf`` (as dj_brdf does); every model with a non-diffuse lobe overrides it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import frame, warps
from .kernels import results


class Sample(NamedTuple):
    """Result of :meth:`BRDF.sample`: ``wi`` (N, 3), ``pdf`` (N,), ``weight`` (N, C)."""

    wi: np.ndarray
    pdf: np.ndarray
    weight: np.ndarray


class BRDF:
    """Base class: subclasses implement ``_eval`` / ``_pdf`` / ``_sample`` on clean input.

    The public methods validate and normalise the input once (see the module docstring),
    so a subclass sees unit float64 ``(N, 3)`` arrays and a boolean ``valid`` mask is
    applied to its result.
    """

    #: number of output channels (3 = linear sRGB under D65, or one per wavelength)
    channels: int = 3
    #: the spec this BRDF was built from (set by the registry), JSON-serialisable
    spec: dict | None = None
    #: whether the model conserves energy (directional albedo <= 1 for every wo)
    energy_conserving: bool = True
    #: whether f depends on wi and wo only through their relative position: invariant under
    #: a common rotation of both about the normal (f independent of phi_h). True here, as
    #: for most models; a model whose f depends on the azimuth of the half vector (brushed
    #: metal, anisotropic roughness) says False. Half-angle tables of three dimensions
    #: hold only isotropic sources (:mod:`brdf.tabulate.tables.bake`).
    isotropic: bool = True

    # -- public interface -------------------------------------------------------------
    def eval(self, wi, wo) -> np.ndarray:
        """f_r(wi, wo) in 1/sr, shape (N, C); 0 below the horizon."""
        return self._eval_into(wi, wo)

    def _eval_into(self, wi, wo) -> np.ndarray:
        """``_eval`` on the valid pairs, written into a fresh (N, C) answer (0 on invalid and
        below-horizon pairs) by :func:`brdf.models.kernels.results.write_rows`."""
        wi, wo, ok = frame.prepare_pair(wi, wo)
        shape = (wi.shape[0], self.channels)
        if ok.all():  # the common case: no gather and scatter of the valid rows
            return results.write_rows(self._eval(wi, wo), np.empty(shape))
        out = np.zeros(shape)
        rows = np.flatnonzero(ok)
        if len(rows):
            results.write_rows(self._eval(wi[rows], wo[rows]), out, rows)
        return out

    def pdf(self, wi, wo) -> np.ndarray:
        """Solid-angle density (1/sr) with which ``sample(wo, .)`` returns ``wi``; (N,)."""
        wi, wo, ok = frame.prepare_pair(wi, wo)
        if ok.all():
            p = np.empty(wi.shape[0])
            p[...] = self._pdf(wi, wo)
            return p
        p = np.zeros(wi.shape[0])
        if ok.any():
            p[ok] = self._pdf(wi[ok], wo[ok])
        return p

    def eval_pdf(self, wi, wo) -> tuple[np.ndarray, np.ndarray]:
        """``(eval(wi, wo), pdf(wi, wo))`` in one call, as a renderer doing multiple
        importance sampling wants them (Mitsuba 3's ``BSDF.eval_pdf``)."""
        return self.eval(wi, wo), self.pdf(wi, wo)

    def sample(self, wo, u) -> Sample:
        """Draw ``wi`` for each ``wo`` from the uniforms ``u`` (N, 3)."""
        wo, u, ok = frame.prepare_sample_args(wo, u)
        n = wo.shape[0]
        every = ok.all()
        if not every:
            wi = np.zeros((n, 3))
            wi[:, 2] = 1.0
            pdf = np.zeros(n)
            weight = np.zeros((n, self.channels))
        if every or ok.any():
            s_wi, s_pdf, s_w = self._sample(wo, u) if every else self._sample(wo[ok], u[ok])
            good = (s_pdf > 0) & np.isfinite(s_pdf) & (s_wi[:, 2] > 0)
            good &= np.all(np.isfinite(s_w), axis=1)
            s_pdf = np.where(good, s_pdf, 0.0)
            s_w = np.where(good[:, None], s_w, 0.0)
            if every:  # no scatter into fresh arrays: the results are the answer
                s_wi = np.array(s_wi, dtype=np.float64)
                return Sample(s_wi, s_pdf, np.ascontiguousarray(np.broadcast_to(s_w, (n, self.channels))))
            wi[ok] = s_wi
            pdf[ok] = s_pdf
            weight[ok] = s_w
        return Sample(wi, pdf, weight)

    #: rows per ``sample`` call of :meth:`albedo` (several directions share a call)
    _ALBEDO_ROWS = 1 << 20

    def albedo(self, wo, n: int = 1 << 16, seed: int = 0, return_error: bool = False):
        """Directional albedo a(wo) = int f cos(theta_i) dwi, shape (M, C).

        The Monte Carlo estimate mean(weight) of ``n`` samples of the model's own
        importance sampler per direction: unbiased wherever the sampler's pdf covers
        f cos(theta_i) (every model's does), and exact for a sampler proportional to it
        (Lambert). Direction j uses the j-th block of ``n`` draws ``u`` of
        ``numpy.random.default_rng(seed).random``, so results are repeatable. Invalid or
        below-horizon ``wo`` give 0. With ``return_error`` also the standard error of each
        estimate, std(weight) / sqrt(n), shape (M, C).
        """
        n = int(n)
        if n < 1:
            raise ValueError(f"albedo: n must be a positive number of samples, got {n}")
        wo = frame.as_directions(wo)
        rng = np.random.default_rng(seed)
        m = wo.shape[0]
        out = np.zeros((m, self.channels))
        err = np.zeros((m, self.channels))
        per = max(1, self._ALBEDO_ROWS // n)
        for start in range(0, m, per):
            k = min(per, m - start)
            u = rng.random((k * n, 3))  # the same stream as k successive (n, 3) draws
            s = self.sample(np.repeat(wo[start:start + k], n, axis=0), u)
            w = s.weight.reshape(k, n, self.channels)
            out[start:start + k] = w.mean(axis=1)
            if return_error:
                err[start:start + k] = w.std(axis=1) / np.sqrt(n)
        return (out, err) if return_error else out

    # -- defaults a model may override --------------------------------------------------
    def _eval(self, wi, wo):  # pragma: no cover - abstract
        raise NotImplementedError

    def _pdf(self, wi, wo):
        return warps.cosine_hemisphere_pdf(wi)

    def _sample(self, wo, u):
        wi = warps.sample_cosine_hemisphere(u[:, 1:])
        pdf = warps.cosine_hemisphere_pdf(wi)
        weight = self._weight(wi, wo, pdf)
        return wi, pdf, weight

    # -- helpers for subclasses ---------------------------------------------------------
    def _weight(self, wi, wo, pdf):
        """f cos(theta_i) / pdf for sampled ``wi`` (0 where invalid or pdf = 0)."""
        ok = (wi[:, 2] > 0) & (pdf > 0)
        w = np.zeros((wi.shape[0], self.channels))
        if ok.any():
            f = self._eval(wi[ok], wo[ok])
            w[ok] = f * (wi[ok, 2] / pdf[ok])[:, None]
        return w

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.spec!r})"

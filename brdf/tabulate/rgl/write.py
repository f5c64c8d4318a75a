"""Writing any BRDF as a ``.bsdf`` file of the RGL format (the reader's inverse).

The tables follow the construction of Dupuy and Jakob 2018 ("An Adaptive Parameterization
for Efficient Material Acquisition and Rendering", sec. 4-5), with the source BRDF in place
of the gonio-photometer:

1. **NDF** on the u^2 grid, from retro-reflection by the power iteration of Dupuy et al. 2015
   ("Extracting Microfacet-based BRDF Parameters from Arbitrary Materials with Power
   Iterations"): for a microfacet BRDF f(w, w) ~ D(w) / (4 sigma(w)^2) (Fresnel constant,
   masking G1 = cos / sigma in both directions), so D_{k+1}(w) = f_Y(w, w) sigma_k(w)^2,
   normalised so that int D cos = 1, sigma_0 = cos theta; :data:`NDF_ITERATIONS` steps.
   For a source that is not a microfacet BRDF this is only a parameterization; the
   ``jacobian`` division below makes f exact at the nodes whatever D is, but f between the
   nodes is only as good as f / D is smooth, so :func:`write` measures the file's error E
   and, where it is over :data:`NDF_CHOICE_ERROR`, also tries the uniform D (and keeps the
   better).
2. **sigma** (projected area) = int D(m) <m, w>+ dm, by quadrature over the NDF's grid.
3. **VNDF** per view node: <wv, m>+ D(m) / sigma(wv), times 2 pi^2 u_x sin theta_m (the u^2
   Jacobian), on its own u^2 grid (phi_m relative to phi_v in isotropic files).
4. **spectra** at the nodes of the primary square, mapped by the VNDF warp to half vectors,
   reflected into light directions: f cos(theta_l) / (D / (4 sigma(wv))) (``jacobian`` = 1),
   with D and sigma interpolated exactly as the reader interpolates them, so the reader
   returns f at those nodes to float32 rounding. **luminance**: the CIE Y of the spectra
   there (plus 1e-3 of its mean, so that every direction the tables reach can be sampled).

Channels: a spectral source (a spec with ``wavelengths``) is written at its own
wavelengths. An RGB source is written through a linear RGB-to-spectrum upsampling: three
smooth basis spectra (Gaussians at 610, 550 and 450 nm, 60 nm wide, on 360-830 nm every 10 nm)
combined by the 3 x 3 matrix that makes their reduction to RGB (:func:`brdf.models.optics.
reduce_to_rgb`) the identity, so reading the file back in RGB returns the source's RGB
exactly (before clamping; saturated colours may give negative spectral values, which the
reader clamps at 0 per wavelength but not in RGB). The ``rgb`` field (the authors' RGB reader)
holds the RGB values.

Isotropic sources (``brdf.isotropic``, True where a model does not say) are written with
one phi_i node; anisotropic ones with :data:`ANISO_PHI` nodes over [-pi, pi] (no symmetry
reduction).
"""

from __future__ import annotations

import numpy as np

from . import tensor
from .model import rgb_weights
from .warp import Marginal2D

#: default resolutions: view nodes, NDF / sigma grid, VNDF grid, primary (spectra) grid. The
#: view nodes are uniform in theta_i: the warps are interpolated linearly between them, and
#: grazing views (a specular peak near the horizon) need nodes there as much as normal ones
#: (docs/rgl-format.md: 8 nodes spaced as u^2 left 2-5 % of error at 66-90 degrees)
THETA_I, NDF_RES, VNDF_RES, RES = 16, 64, 48, 32
#: E (brdf.tabulate.metrics) above which the writer also tries the uniform NDF, on how many
#: pairs it measures, and the seed of those pairs
NDF_CHOICE_ERROR, NDF_CHOICE_PAIRS, NDF_CHOICE_SEED = 0.05, 1 << 15, 7
#: E above which :func:`write` refuses to write a file (it would misrepresent the source)
MAX_WRITE_ERROR = 0.10
#: phi_i nodes of an anisotropic file
ANISO_PHI = 17
NDF_ITERATIONS = 4
#: the RGB upsampling: wavelength grid (nm) and basis (Gaussian centres and width)
UPSAMPLE_LAMBDA = np.arange(360.0, 831.0, 10.0)
_CENTRES = (610.0, 550.0, 450.0)
_WIDTH = 60.0
_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def upsampling_basis() -> np.ndarray:
    """(3, L) spectra on :data:`UPSAMPLE_LAMBDA` whose reductions to linear sRGB are the unit
    vectors: ``rgb @ basis`` is a spectrum whose RGB is ``rgb``."""
    g = np.stack([np.exp(-0.5 * ((UPSAMPLE_LAMBDA - c) / _WIDTH) ** 2) for c in _CENTRES])
    return np.linalg.inv(g @ rgb_weights(UPSAMPLE_LAMBDA)) @ g  # row j of g @ weights: RGB of Gaussian j


def _u_grid(n):
    """(theta, phi) (n, n) of the u^2 grid: rows phi, columns theta."""
    ux, uy = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    return ux, uy, ux ** 2 * (np.pi / 2), (2 * uy - 1) * np.pi


def _dirs(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def _luminance(values, spectral_weights):
    return np.maximum((values @ spectral_weights) @ _LUMINANCE, 0.0)


def _ndf_sigma(brdf, lum_weights, n, ndf: str = "retro"):
    """(D (n, n), sigma (n, n)) on the u^2 grid: by the power iteration from retro-reflection
    (``ndf="retro"``, module docstring), or the uniform D = 1 / pi (``"uniform"``: a
    parameterization for sources far from a microfacet BRDF, e.g. Oren-Nayar, whose
    retro-reflection peak at grazing angles sends the power iteration's D there)."""
    ux, _, theta, phi = _u_grid(n)
    w = _dirs(theta, phi).reshape(-1, 3)
    w[:, 2] = np.maximum(w[:, 2], 1e-6)  # the last column sits on the horizon
    w = w / np.linalg.norm(w, axis=1)[:, None]
    # solid angle of each node: trapezoid weights in u times the u^2 Jacobian 2 pi^2 u sin theta
    tw = np.full(n, 1.0 / (n - 1))
    tw[[0, -1]] *= 0.5
    dA = (tw[None, :] * tw[:, None] * 2 * np.pi ** 2 * ux * np.sin(theta)).reshape(-1)
    cos = w[:, 2]

    def projected_area(d):  # sigma(w) = int D(m) <m, w>+ dm
        sigma = np.empty_like(cos)
        for s in range(0, len(w), 512):
            sigma[s:s + 512] = np.maximum(w[s:s + 512] @ w.T, 0.0) @ (d * dA)
        return np.maximum(sigma, 1e-6)

    if ndf == "uniform":
        d = np.full_like(cos, 1.0 / np.pi)
        d = d / float(np.sum(d * cos * dA))  # int D cos = 1 on the grid's quadrature
        return d.reshape(n, n), projected_area(d).reshape(n, n)
    retro = _luminance(brdf.eval(w, w), lum_weights)
    sigma = cos.copy()
    d = None
    for _ in range(NDF_ITERATIONS):
        d = retro * sigma ** 2
        d = d / max(float(np.sum(d * cos * dA)), 1e-300)
        sigma = projected_area(d)
    return d.reshape(n, n), sigma.reshape(n, n)


def tables(brdf, theta_i=THETA_I, ndf_res=NDF_RES, vndf_res=VNDF_RES, res=RES, spectral=True,
           ndf: str = "retro") -> dict:
    """The fields of the ``.bsdf`` file of ``brdf`` (see the module docstring): a spectral
    file (``wavelengths``, ``spectra`` and ``rgb``, for Mitsuba's spectral variants and pbrt),
    or with ``spectral=False`` an RGB file (``rgb`` only, for Mitsuba's RGB variants, which
    refuse files with ``wavelengths``). ``ndf``: "retro" (the power iteration) or "uniform"
    (:func:`_ndf_sigma`)."""
    if ndf not in ("retro", "uniform"):
        raise ValueError(f"rgl: ndf {ndf!r} is not 'retro' or 'uniform'")
    spec = getattr(brdf, "spec", None) or {}
    wavelengths = spec.get("wavelengths")
    if wavelengths is not None:
        lam = np.asarray(wavelengths, dtype=np.float64)
        to_rgb = rgb_weights(lam)
        to_spectrum = np.eye(lam.size)
    else:
        if brdf.channels != 3:
            raise ValueError(f"rgl: a source of {brdf.channels} channels without wavelengths in its spec")
        lam = UPSAMPLE_LAMBDA
        to_rgb = np.eye(3)
        to_spectrum = upsampling_basis()
    iso = bool(getattr(brdf, "isotropic", True))
    phi_i = np.array([0.0]) if iso else np.linspace(-np.pi, np.pi, ANISO_PHI)
    theta_nodes = np.linspace(0, 1, theta_i) * (np.pi / 2) * 0.999
    ndf, sigma = _ndf_sigma(brdf, to_rgb, ndf_res, ndf)
    ndf32, sigma32 = ndf.astype(np.float32), sigma.astype(np.float32)
    d_interp = Marginal2D(ndf32[None, None], normalize=False)
    s_interp = Marginal2D(sigma32[None, None], normalize=False)
    P, T = phi_i.size, theta_nodes.size
    vx, _, vt, vp = _u_grid(vndf_res)
    vndf = np.empty((P, T, vndf_res, vndf_res))
    for p in range(P):
        for t in range(T):
            v = _dirs(theta_nodes[t], phi_i[p])
            m = _dirs(vt, vp + (phi_i[p] if iso else 0.0))
            du = np.stack([vx.ravel(), ((vp.ravel() + (phi_i[p] if iso else 0.0) + np.pi) / (2 * np.pi)) % 1.0], 1)
            dm = d_interp.eval(du)[:, 0].reshape(vndf_res, vndf_res)
            vndf[p, t] = np.maximum(m @ v, 0.0) * dm * 2 * np.pi ** 2 * vx * np.sin(vt) + 1e-8
    vndf32 = vndf.astype(np.float32)
    warp = Marginal2D(vndf32, phi_i.astype(np.float32), theta_nodes.astype(np.float32))
    sx, sy = np.meshgrid(np.linspace(0, 1, res), np.linspace(0, 1, res))
    s = np.stack([sx.ravel(), sy.ravel()], axis=1)
    values = np.empty((P, T, brdf.channels, res, res))
    for p in range(P):
        for t in range(T):
            par = np.array([np.float32(phi_i[p]), np.float32(theta_nodes[t])], dtype=np.float64)
            u_m, _ = warp.sample(s, par)
            phi_m = (2 * u_m[:, 1] - 1) * np.pi + (par[0] if iso else 0.0)
            m = _dirs(u_m[:, 0] ** 2 * (np.pi / 2), phi_m)
            v = _dirs(par[1], par[0])
            l = 2 * (m @ v)[:, None] * m - v
            ok = l[:, 2] > 0
            u_v = np.array([[np.sqrt(par[1] * 2 / np.pi), (par[0] + np.pi) / (2 * np.pi)]])
            d = d_interp.eval(np.stack([u_m[:, 0], (phi_m - (par[0] if iso else 0.0) + np.pi) / (2 * np.pi) % 1.0], 1))
            scale = d[:, 0] / (4 * s_interp.eval(u_v)[0, 0])
            f = np.zeros((len(s), brdf.channels))
            if ok.any():
                f[ok] = brdf.eval(l[ok], np.broadcast_to(v, (int(ok.sum()), 3))) * l[ok, 2:3]
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(scale[:, None] > 0, f / scale[:, None], 0.0)
            values[p, t] = f.T.reshape(brdf.channels, res, res)
    lum = _luminance(np.moveaxis(values, 2, -1), to_rgb)
    lum = lum + 1e-3 * max(float(lum.mean()), 1e-12)
    spectra = np.einsum("ptchw,cl->ptlhw", values, to_spectrum) if spectral else None
    rgb = np.einsum("ptchw,cr->ptrhw", values, to_rgb)
    description = f"baked from {spec}" if spec else f"baked from {type(brdf).__name__}"
    out = {"description": description, "phi_i": phi_i.astype(np.float32), "theta_i": theta_nodes.astype(np.float32),
           "ndf": ndf32, "sigma": sigma32, "vndf": vndf32, "luminance": lum.astype(np.float32)}
    if spectral:
        out.update(wavelengths=lam.astype(np.float32), spectra=spectra.astype(np.float32))
    out.update(rgb=rgb.astype(np.float32), jacobian=np.array([1], np.uint8))
    return out


def _round_trip_error(brdf, fields: dict, folder: str) -> float:
    """E (:mod:`brdf.tabulate.metrics`) of ``fields`` written and read back, against ``brdf``."""
    import os

    from brdf.tabulate import metrics

    from .model import RGLBRDF

    path = os.path.join(folder, "candidate.bsdf")
    tensor.write(path, fields)
    return float(metrics.projected_rmse(RGLBRDF(path), brdf, n=NDF_CHOICE_PAIRS, seed=NDF_CHOICE_SEED))


def write(brdf, path, max_error: float | None = None, **options) -> float:
    """Write ``brdf`` (a BRDF, or a spec) as a ``.bsdf`` file at ``path``, atomically;
    ``options`` those of :func:`tables`. Returns the file's E against ``brdf`` measured on
    :data:`NDF_CHOICE_PAIRS` pairs (also in its ``description``); ``ValueError`` (and no
    file) when that E exceeds ``max_error`` (default :data:`MAX_WRITE_ERROR`).

    Without an ``ndf`` option the NDF is chosen by that measurement: the power iteration's,
    and where its E exceeds :data:`NDF_CHOICE_ERROR`, the uniform one if that is lower."""
    import tempfile

    if not hasattr(brdf, "eval"):
        from brdf import models

        brdf = models.from_spec(brdf)
    with tempfile.TemporaryDirectory(prefix="brdf-rgl-") as folder:
        if "ndf" in options:
            fields = tables(brdf, **options)
            error = _round_trip_error(brdf, fields, folder)
        else:
            fields = tables(brdf, ndf="retro", **options)
            error = _round_trip_error(brdf, fields, folder)
            if not error <= NDF_CHOICE_ERROR:
                other = tables(brdf, ndf="uniform", **options)
                other_error = _round_trip_error(brdf, other, folder)
                if other_error < error or not np.isfinite(error):
                    fields, error = other, other_error
    max_error = MAX_WRITE_ERROR if max_error is None else float(max_error)
    if not error <= max_error:
        raise ValueError(f"rgl: the RGL parameterization holds this source with error E {100 * error:.3g} % "
                         f"(on {NDF_CHOICE_PAIRS} pairs), over {100 * max_error:g} %: no file written "
                         f"(sharp grazing peaks and mixed diffuse-specular models are its known limit; "
                         f"docs/rgl-format.md)")
    fields["description"] += f"; E {100 * error:.3g} % on {NDF_CHOICE_PAIRS} pairs (brdf.tabulate.metrics)"
    tensor.write(path, fields)
    return error

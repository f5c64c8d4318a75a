"""The project's one error metric: projected relative RMSE of the luminance.

E = sqrt( mean( ((Y' - Y) cos theta_i cos theta_o)^2 ) / mean( (Y cos theta_i cos theta_o)^2 ) )

over direction pairs (wi, wo) drawn independently and uniformly on the upper hemisphere,
where Y is the luminance of f (see :func:`luminance`) and Y' that of the approximation.
Weighting by both cosines measures the error as it shows in reflected radiance and
keeps grazing pairs (where f may blow up) from dominating. Every error the project
states (bake headers, docs, benchmarks, tests) is computed here.
"""

from __future__ import annotations

import numpy as np

from brdf.models import warps

#: Rec. 709 / linear sRGB luminance weights (CIE Y of the D65-balanced primaries)
RGB_LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
#: the default number of direction pairs for a stated error
DEFAULT_PAIRS = 1 << 20
METRIC_NAME = "projected relative RMSE of luminance, uniform hemisphere pairs"


def luminance(f: np.ndarray) -> np.ndarray:
    """Luminance of (N, C) values: Rec. 709 weights for RGB, the value itself for one
    channel, and the mean over channels for spectral data (equal weights: no CMF)."""
    f = np.asarray(f, dtype=np.float64)
    if f.shape[1] == 3:
        return f @ RGB_LUMINANCE
    return f.mean(axis=1)


def random_pairs(n: int, seed: int = 0):
    """``n`` pairs (wi, wo) uniform on the upper hemisphere (z > 0), seeded."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, 4))
    # 1 - u keeps z in (0, 1]: no pair exactly on the horizon
    u[:, 0] = 1.0 - u[:, 0]
    u[:, 2] = 1.0 - u[:, 2]
    return warps.sample_uniform_hemisphere(u[:, :2]), warps.sample_uniform_hemisphere(u[:, 2:])


def projected_rmse(approx, reference, n: int = DEFAULT_PAIRS, seed: int = 0,
                   batch: int = 1 << 18) -> float:
    """E of BRDF ``approx`` against BRDF ``reference`` over ``n`` random pairs."""
    num = 0.0
    den = 0.0
    done = 0
    rng_seed = np.random.SeedSequence(seed)
    for s in rng_seed.spawn((n + batch - 1) // batch):
        m = min(batch, n - done)
        wi, wo = random_pairs(m, seed=s)
        w = wi[:, 2] * wo[:, 2]
        y = luminance(reference.eval(wi, wo)) * w
        y2 = luminance(approx.eval(wi, wo)) * w
        num += float(np.sum((y2 - y) ** 2))
        den += float(np.sum(y * y))
        done += m
    return float(np.sqrt(num / den)) if den > 0 else (0.0 if num == 0 else float("inf"))


def projected_rmse_values(f_approx, f_ref, wi, wo) -> float:
    """E from values already evaluated at the pairs (wi, wo) (for callers with own samples)."""
    w = wi[:, 2] * wo[:, 2]
    y = luminance(f_ref) * w
    y2 = luminance(f_approx) * w
    den = float(np.sum(y * y))
    num = float(np.sum((y2 - y) ** 2))
    return float(np.sqrt(num / den)) if den > 0 else (0.0 if num == 0 else float("inf"))


LOG_ERROR_NAME = "mean |log(1 + f' cos theta_i) - log(1 + f cos theta_i)|, uniform hemisphere pairs"


def log_error_values(f_approx, f_ref, wi) -> float:
    """The log error of Sztrajman et al. 2021 (eq. 2, their loss and error measure),
    mean over pairs and channels of |log(1 + f' cos theta_i) - log(1 + f cos theta_i)|,
    from values already evaluated at the pairs (wi, wo)."""
    c = np.maximum(np.asarray(wi, dtype=np.float64)[:, 2], 0.0)[:, None]
    a = np.log1p(np.maximum(np.asarray(f_approx, dtype=np.float64), 0.0) * c)
    b = np.log1p(np.maximum(np.asarray(f_ref, dtype=np.float64), 0.0) * c)
    return float(np.mean(np.abs(a - b))) if a.size else 0.0


def log_error(approx, reference, n: int = DEFAULT_PAIRS, seed: int = 0, batch: int = 1 << 18) -> float:
    """The log error (:func:`log_error_values`) of BRDF ``approx`` against ``reference``
    over ``n`` random pairs (the same pairs as :func:`projected_rmse` with that seed)."""
    total = 0.0
    count = 0
    done = 0
    for s in np.random.SeedSequence(seed).spawn((n + batch - 1) // batch):
        m = min(batch, n - done)
        wi, wo = random_pairs(m, seed=s)
        fr = reference.eval(wi, wo)
        total += log_error_values(approx.eval(wi, wo), fr, wi) * fr.size
        count += fr.size
        done += m
    return total / count if count else 0.0

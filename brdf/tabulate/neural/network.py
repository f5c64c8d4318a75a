"""The network of a neural BRDF fit and its input transform (Sztrajman, Rainer, Ritschel &
Weyrich 2021, "Neural BRDF Representation and Importance Sampling", sec. 3), in numpy.

    x  = [h_x, h_y, h_z, d_x, d_y, d_z],  h = (sin th, 0, cos th),
         d = (sin td cos pd, sin td sin pd, cos td)
    a_k = relu(a_(k-1) W_k + b_k)  (hidden layers),  z = a_(L-1) W_L + b_L
    f  = max(exp(z) - 1, 0)  (0 where not finite)

with (th, td, pd) the Rusinkiewicz angles of (wi, wo) and pd folded into [0, pi) by
reciprocity, as MERL stores it (so f(wi, wo) = f(wo, wi) exactly). The shipped NBRDF fits
(:mod:`.nbrdf`) and the fits trained here (:mod:`.fit`) are this network with other weights.

The weights are float32, as trained and shipped; they are evaluated in float64, one row
at a time in a fixed order by a compiled kernel, so a pair's value does not depend on the
batch it comes in. (A float32 matrix product rounds its sums differently with the kernel
the BLAS library picks for the batch size and the CPU: one pair's value then changes with
the batch, by up to 2e-5 relative on the shipped fits.) The float32 evaluation given with
the data differs from this one only by its own rounding: at most 2e-4 relative on the
shipped fits' 90x90x180 bin centres (where exp(z) - 1 is small against 1, float32 loses
relative accuracy), median 3e-7. :mod:`.onnx_export` writes that float32 network into the
ONNX files renderers load.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from brdf.models.base import BRDF
from brdf.models.halfdiff import fold_phi_d, to_halfdiff


def net_inputs(theta_h, theta_d, phi_d) -> np.ndarray:
    """x = [h, d] (N, 6) float64 of Rusinkiewicz angles (``phi_d`` already folded)."""
    theta_h, theta_d, phi_d = (np.ravel(a) for a in (theta_h, theta_d, phi_d))
    x = np.empty((theta_h.size, 6))
    x[:, 0] = np.sin(theta_h)
    x[:, 1] = 0.0
    x[:, 2] = np.cos(theta_h)
    sd = np.sin(theta_d)
    x[:, 3] = sd * np.cos(phi_d)
    x[:, 4] = sd * np.sin(phi_d)
    x[:, 5] = np.cos(theta_d)
    return x


#: rows per parallel task of the kernel; a smaller batch is evaluated on the calling thread
_ROWS = 256


@njit(cache=True, inline="always")
def _mlp_block(x, flat, shapes, out, start, stop):
    """out[r] = the network at x[r] for r in [start, stop): layer k is ``shapes[k] =
    (n_in, n_out)``, its W (row major, (n_in, n_out)) then b one after the other in
    ``flat``. Every sum runs over the inputs in order, so a row's value is independent of
    the other rows of the batch."""
    n_layers = shapes.shape[0]
    width = x.shape[1]
    for k in range(n_layers):
        width = max(width, shapes[k, 1])
    a = np.empty(width)
    z = np.empty(width)
    for r in range(start, stop):
        for i in range(x.shape[1]):
            a[i] = x[r, i]
        at = 0
        for k in range(n_layers):
            n_in, n_out = shapes[k, 0], shapes[k, 1]
            bias = at + n_in * n_out
            for j in range(n_out):
                z[j] = flat[bias + j]
            for i in range(n_in):
                ai = a[i]
                row = at + i * n_out
                for j in range(n_out):
                    z[j] += ai * flat[row + j]
            at = bias + n_out
            if k < n_layers - 1:
                for j in range(n_out):
                    a[j] = z[j] if z[j] > 0.0 else 0.0
        for j in range(shapes[n_layers - 1, 1]):
            f = math.expm1(z[j])
            out[r, j] = f if 0.0 < f < math.inf else 0.0  # an overflowing exp is not a value


@njit(cache=True, nogil=True)
def _mlp_serial(x, flat, shapes, out):
    _mlp_block(x, flat, shapes, out, 0, x.shape[0])


@njit(parallel=True, cache=True, nogil=True)
def _mlp_parallel(x, flat, shapes, out):
    for task in prange((x.shape[0] + _ROWS - 1) // _ROWS):
        _mlp_block(x, flat, shapes, out, task * _ROWS, min(x.shape[0], (task + 1) * _ROWS))


def pack(weights) -> tuple[np.ndarray, np.ndarray]:
    """(flat float64 weights, (L, 2) layer shapes) of [W1, b1, ..., WL, bL] for :func:`mlp`."""
    flat = np.concatenate([np.asarray(w, dtype=np.float64).ravel() for w in weights])
    shapes = np.array([np.shape(w) for w in weights[0::2]], dtype=np.int64)
    return flat, shapes


def mlp(x: np.ndarray, packed) -> np.ndarray:
    """The network on inputs x (N, n_in), float64 (N, C) out: relu hidden layers, then
    max(exp(z) - 1, 0), 0 where not finite. ``packed`` is :func:`pack`'s result."""
    flat, shapes = packed
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != shapes[0, 0]:
        raise ValueError(f"network inputs: expected (N, {shapes[0, 0]}), got {x.shape}")
    out = np.empty((x.shape[0], int(shapes[-1, 1])))
    (_mlp_parallel if x.shape[0] > _ROWS else _mlp_serial)(x, flat, shapes, out)
    return out


class NetworkBRDF(BRDF):
    """A neural fit's network as a BRDF, evaluated in float64 (see the module notes)."""

    name = "network"
    energy_conserving = False

    def __init__(self, weights):
        #: float32 weights as given (trained, shipped); the kernel reads exact float64 copies
        self.weights = tuple(np.asarray(w, dtype=np.float32) for w in weights)
        self.packed = pack(self.weights)
        self.channels = int(self.weights[-1].shape[0])

    def eval_angles(self, theta_h, theta_d, phi_d) -> np.ndarray:
        """f at Rusinkiewicz angles (``phi_d`` folded here), (N, C) float64."""
        return mlp(net_inputs(theta_h, theta_d, fold_phi_d(np.ravel(phi_d))), self.packed)

    def _eval(self, wi, wo):
        theta_h, _, theta_d, phi_d = to_halfdiff(wi, wo)
        return self.eval_angles(theta_h, theta_d, phi_d)

"""Independent references for the neural fits' network: the data description's formula
written out one row at a time, the network in plain float64 numpy, and bounds on what
float32 arithmetic may change in the network and in the ONNX graph's input transform.

The bound is the standard forward error bound of a dot product (Higham, "Accuracy and
Stability of Numerical Algorithms", 2nd ed., eq. 3.5): a float32 sum of n products plus a
bias, in any order and with or without fused multiply-adds, is within
gamma_(n+1) (|a| |W| + |b|) of the exact value, gamma_m = m u / (1 - m u), u = 2^-24. An
error e already in a layer's input adds |W| e; ReLU does not increase it. At the output,
exp turns an error e_z of z into a relative error e^(e_z) - 1 of exp(z) = 1 + f, and exp's
own rounding and the subtraction of 1 add a few u of (1 + f): float32 exp in numpy and
onnxruntime is accurate to a few ulp, and EXP_ULPS of them are allowed. The bound holds for
every order of summation, so on every CPU and BLAS kernel.
"""

from __future__ import annotations

import numpy as np

U32 = 2.0 ** -24
#: ulps allowed for a float32 exp (library exps are accurate to 1-4 ulp)
EXP_ULPS = 8


#: roundings of h's components that the ONNX graph's transform performs on any path, with
#: room to spare (see :func:`transform_error_bound`)
TRANSFORM_ROUNDINGS = 64


def reference_network(weights, x) -> np.ndarray:
    """The network at inputs x (N, 6) in float64 numpy matrix products."""
    w = [np.asarray(a, dtype=np.float64) for a in weights]
    a = np.asarray(x, dtype=np.float64)
    for k in range(0, len(w) - 2, 2):
        a = np.maximum(a @ w[k] + w[k + 1], 0.0)
    with np.errstate(over="ignore"):
        f = np.exp(a @ w[-2] + w[-1]) - 1.0
    return np.where(np.isfinite(f) & (f > 0), f, 0.0)


def transform_error_bound(theta_h) -> np.ndarray:
    """(N, 1) bound on the error of the float32 network inputs x that the ONNX graph
    computes from float32 unit directions (:mod:`brdf.tabulate.neural.onnx_export`).

    Each correctly rounded float32 operation on quantities of size <= 2 adds at most
    2u; the azimuth of h comes from (h_x, h_y) / rho with rho = |h| sin theta_h, so each
    rounding of h's components moves it by u / sin theta_h, and d's components with it.
    With TRANSFORM_ROUNDINGS such terms: |dx| <= N u (1 + 1 / sin theta_h), capped at 2
    (the components lie in [-1, 1]).
    """
    theta_h = np.asarray(theta_h, dtype=np.float64).reshape(-1, 1)
    with np.errstate(divide="ignore"):
        bound = TRANSFORM_ROUNDINGS * U32 * (1 + 1 / np.sin(theta_h))
    return np.minimum(bound, 2.0)


def reference_eval(weights, theta_h, theta_d, phi_d) -> np.ndarray:
    """f of the data description's formula, one pair at a time, float64 (phi_d folded)."""
    w = [np.asarray(a, dtype=np.float64) for a in weights]
    out = []
    for th, td, pd in zip(theta_h, theta_d, phi_d):  # one pair at a time, as written
        a = np.array([np.sin(th), 0.0, np.cos(th), np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd),
                      np.cos(td)])
        for k in range(0, len(w) - 2, 2):
            a = np.maximum(a @ w[k] + w[k + 1], 0.0)
        out.append(np.maximum(np.exp(a @ w[-2] + w[-1]) - 1.0, 0.0))
    return np.array(out)


def float32_error_bound(weights, x, x_error=0.0) -> np.ndarray:
    """(N, C) bound on |f_float32 - f_exact| of the network at inputs ``x`` (N, 6), whose
    own error is at most ``x_error`` (a number or (N, 1)); see the module notes."""
    w = [np.asarray(a, dtype=np.float64) for a in weights]
    a = np.asarray(x, dtype=np.float64)
    err = np.broadcast_to(np.asarray(x_error, dtype=np.float64), a.shape[:1] + (1,)) * np.ones_like(a)
    n_layers = len(w) // 2
    for k in range(n_layers):
        W, b = w[2 * k], w[2 * k + 1]
        m = W.shape[0] + 1
        gamma = m * U32 / (1 - m * U32)
        z = a @ W + b
        err = gamma * ((np.abs(a) + err) @ np.abs(W) + np.abs(b)) + err @ np.abs(W)
        a = np.maximum(z, 0.0) if k < n_layers - 1 else z
    one_plus_f = np.exp(a)
    return one_plus_f * (np.expm1(err) * (1 + EXP_ULPS * U32) + (EXP_ULPS + 1) * U32)


def network_lipschitz(weights) -> float:
    """A bound on |z(x) - z(y)|_inf / |x - y|_inf: the product of the layers' inf-norms
    (ReLU is 1-Lipschitz)."""
    out = 1.0
    for W in weights[0::2]:
        out *= float(np.abs(np.asarray(W, dtype=np.float64)).sum(axis=0).max())
    return out

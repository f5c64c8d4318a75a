"""Compact neural fits of any BRDF or table (Sztrajman, Rainer, Ritschel & Weyrich 2021,
"Neural BRDF Representation and Importance Sampling"), trained with PyTorch on the CPU.

>>> from brdf import tabulate
>>> result = tabulate.fit({"model": "nbrdf", "material": "chrome"}, seed=0)
>>> result.validation                       # {"E": ..., "log_error": ..., "pairs": ...}
>>> result.save("chrome.onnx")              # :mod:`brdf.tabulate.neural.onnx_export`

Parameters
----------
==========  =========================================================  =====  ==========  ============
name        meaning                                                    unit   range       default
==========  =========================================================  =====  ==========  ============
hidden      widths of the ReLU hidden layers                           --     >= 1 each   (21, 21)
epochs      passes over the training pairs                             --     >= 1        EPOCHS
samples     training pairs (drawn once, above the horizon)             --     >= 1024     SAMPLES
batch       pairs per optimiser step                                   --     >= 1        BATCH
lr          initial Adam step size (cosine decay to lr / 100)          --     > 0         LR
seed        seeds the pairs, the initial weights and the batch order   --     int         0
threads     torch threads while training                               --     >= 1        1
==========  =========================================================  =====  ==========  ============

Method (the paper's, sec. 3 and 4, with the choices measured in docs/neural.md)
-------------------------------------------------------------------------------
* Input: the Cartesian half vector with phi_h = 0, h = (sin theta_h, 0, cos theta_h), and
  difference vector d = (sin theta_d cos phi_d, sin theta_d sin phi_d, cos theta_d), phi_d
  folded into [0, pi) by reciprocity (isotropic materials only).
* Network: ReLU hidden layers, linear last layer z, output f = exp(z) - 1 (clamped at 0 when
  evaluated; unclamped while training so that the gradient never vanishes).
* Loss: the paper's mean |log(1 + f' cos theta_i) - log(1 + f cos theta_i)| over the batch
  and channels (:func:`brdf.tabulate.metrics.log_error_values`).
* Pairs: (theta_h, theta_d, phi_d) with theta_h = u^2 pi/2 (MERL's sqrt spacing: dense
  where specular peaks are), theta_d and phi_d uniform, pairs below the horizon dropped.
  A table source is read with its own lookup, and pairs whose nearest bin is not measured
  (in any channel) are left out.
* Reproducible: the pairs come from ``numpy.random.default_rng(seed)``, the initial weights
  and batch order from ``torch.manual_seed(seed)``, with deterministic algorithms and a
  fixed thread count, so two fits with the same arguments give identical weights on the
  same machine and torch build.

After training, E (:func:`brdf.tabulate.metrics.projected_rmse`) and the log error
(:func:`brdf.tabulate.metrics.log_error`) of the network (:class:`.network.NetworkBRDF`)
against the source are measured on ``validation_pairs`` uniform hemisphere pairs
(independent of the training pairs).

Known limits: isotropic only; the fit is smooth and can round off a specular peak narrower
than the training pairs resolve; torch is needed only here (the ``train`` extra).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

import numpy as np

from brdf import models
from brdf.models.base import BRDF
from brdf.models.halfdiff import from_halfdiff

from .. import metrics

from . import onnx_export
from .network import NetworkBRDF, net_inputs

EPOCHS = 80
SAMPLES = 1 << 19
BATCH = 1024
LR = 5e-3
HIDDEN = (21, 21)
VALIDATION_PAIRS = 1 << 18
LOSS_NAME = "mean |log(1 + f' cos theta_i) - log(1 + f cos theta_i)| over the training pairs, last epoch"


@dataclass
class FitResult:
    """A trained fit: float32 ``weights`` [W1, b1, ...] (W: (in, out)) and its record."""

    weights: list
    source: dict
    loss: float
    validation: dict
    train_seconds: float
    settings: dict
    cpu_seconds: float = 0.0
    history: list = field(default_factory=list)

    @property
    def channels(self) -> int:
        return int(self.weights[-1].shape[0])

    @property
    def parameters(self) -> int:
        return onnx_export.parameter_count(self.weights)

    def brdf(self) -> NetworkBRDF:
        return NetworkBRDF(self.weights)

    def metadata(self) -> dict:
        return {"source": self.source, "loss": f"{self.loss:.6g}", "validation": self.validation,
                "loss_name": LOSS_NAME, "training": self.settings,
                "train_seconds": f"{self.train_seconds:.1f}"}

    def save(self, path) -> None:
        """Write the ONNX file (:func:`brdf.tabulate.neural.onnx_export.write`)."""
        onnx_export.write(path, self.weights, self.metadata())


# -- sources -------------------------------------------------------------------------------
def resolve_source(source) -> tuple[BRDF, dict]:
    """(BRDF, provenance) of a BRDF, a spec (dict or JSON), or a table file path."""
    from ..tables.bake import describe_source
    from ..tables.table import HalfAngleTable, sha256_file

    if isinstance(source, (str, os.PathLike)) and os.path.splitext(os.fspath(source))[1].lower() in (
            ".binary", ".exr"):
        from ..tables.io import load

        path = os.fspath(source)
        table = load(path)
        return table, {"file": os.path.basename(path), "sha256": sha256_file(path)}
    if isinstance(source, BRDF):
        if isinstance(source, HalfAngleTable) and source.path and os.path.isfile(source.path):
            return source, {"file": os.path.basename(source.path), "sha256": sha256_file(source.path)}
        return source, describe_source(source)
    brdf = models.from_spec(source)
    return brdf, dict(brdf.spec)


def training_pairs(brdf: BRDF, n: int, rng: np.random.Generator):
    """``n`` training pairs: net inputs x (n, 6) float32, cos theta_i (n,), f (n, C).

    theta_h = u^2 pi/2, theta_d, phi_d uniform; below-horizon pairs and (for a table)
    pairs whose nearest bin is not measured are dropped and redrawn.
    """
    from ..tables.table import HalfAngleTable

    xs, cs, fs = [], [], []
    have = 0
    while have < n:
        m = int((n - have) * 1.4) + 1024
        u = rng.random((m, 3))
        th = u[:, 0] ** 2 * (np.pi / 2)
        td = u[:, 1] * (np.pi / 2)
        pd = u[:, 2] * np.pi
        wi, wo = from_halfdiff(th, 0.0, td, pd)
        keep = (wi[:, 2] > 1e-6) & (wo[:, 2] > 1e-6)
        if isinstance(brdf, HalfAngleTable):
            keep &= _measured_nearest(brdf, th, td, pd)
        th, td, pd, wi, wo = th[keep], td[keep], pd[keep], wi[keep], wo[keep]
        f = brdf.eval(wi, wo)
        ok = np.all(np.isfinite(f), axis=1)
        xs.append(net_inputs(th[ok], td[ok], pd[ok]).astype(np.float32))
        cs.append(wi[ok, 2])
        fs.append(np.maximum(f[ok], 0.0))
        have += int(ok.sum())
    x, c, f = (np.concatenate(a)[:n] for a in (xs, cs, fs))
    return x, c, f


def _measured_nearest(table, th, td, pd) -> np.ndarray:
    nh, nd, npd = table.shape
    uh = np.sqrt(th / (np.pi / 2)) if table.theta_h == "sqrt" else th / (np.pi / 2)
    i = np.clip((uh * nh).astype(np.int64), 0, nh - 1)
    j = np.clip((td / (np.pi / 2) * nd).astype(np.int64), 0, nd - 1)
    k = np.clip((pd / np.pi * npd).astype(np.int64), 0, npd - 1)
    return table.measured.all(axis=-1)[i, j, k]


# -- training ------------------------------------------------------------------------------
def _network(torch, hidden, channels: int, seed: int):
    """The MLP 6 -> hidden... -> channels with torch's default initialisation, seeded."""
    torch.manual_seed(seed)
    layers = []
    width = 6
    for h in hidden:
        layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
        width = h
    layers.append(torch.nn.Linear(width, channels))
    return torch.nn.Sequential(*layers)


def _weights_of(torch, net) -> list:
    out = []
    for layer in net:
        if isinstance(layer, torch.nn.Linear):
            out.append(layer.weight.detach().numpy().T.astype(np.float32).copy())
            out.append(layer.bias.detach().numpy().astype(np.float32).copy())
    return out


def initial_weights(hidden=HIDDEN, channels: int = 3, seed: int = 0) -> list:
    """The untrained weights :func:`fit` starts from with this ``seed``."""
    import torch

    return _weights_of(torch, _network(torch, tuple(int(h) for h in hidden), channels, seed))


def fit(source, hidden=HIDDEN, epochs: int = EPOCHS, samples: int = SAMPLES, seed: int = 0,
        batch: int = BATCH, lr: float = LR, threads: int = 1, progress: bool = True,
        validation_pairs: int = VALIDATION_PAIRS, validation_seed: int = 1, loss: str = "l1") -> FitResult:
    """Train a neural fit of ``source`` (BRDF, spec, table or table file); see the module notes."""
    import torch

    hidden = tuple(int(h) for h in hidden)
    if not hidden or min(hidden) < 1:
        raise ValueError(f"hidden: expected positive layer widths, got {hidden!r}")
    if int(epochs) < 1:
        raise ValueError(f"epochs: expected a positive number, got {epochs}")
    if int(samples) < 1024:
        raise ValueError(f"samples: expected at least 1024 training pairs, got {samples}")
    if int(batch) < 1 or not lr > 0 or int(threads) < 1:
        raise ValueError("batch and threads must be positive, lr > 0")
    if loss not in ("l1", "l2"):
        raise ValueError(f"loss: {loss!r} is not one of ['l1', 'l2']")
    l1 = loss == "l1"
    brdf, provenance = resolve_source(source)
    rng = np.random.default_rng(seed)
    x, c, f = training_pairs(brdf, int(samples), rng)
    channels = f.shape[1]

    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(True)
    t0 = time.perf_counter()
    c0 = time.process_time()
    try:
        net = _network(torch, hidden, channels, seed)
        X = torch.from_numpy(x)
        C = torch.from_numpy(c.astype(np.float32))[:, None]
        T = torch.log1p(torch.from_numpy(f.astype(np.float32)) * C)
        n = X.shape[0]
        steps_per_epoch = max(1, n // int(batch))
        total = steps_per_epoch * int(epochs)
        opt = torch.optim.Adam(net.parameters(), lr=lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=total, eta_min=lr / 100)
        gen = torch.Generator().manual_seed(seed)
        history = []
        from tqdm import tqdm

        bar = tqdm(range(int(epochs)), desc="fit", unit="epoch", disable=not progress, leave=False)
        for _ in bar:
            perm = torch.randperm(n, generator=gen)
            running = 0.0
            for s in range(steps_per_epoch):
                idx = perm[s * batch:(s + 1) * batch]
                z = net(X[idx])
                pred = torch.log1p(torch.expm1(z) * C[idx])
                diff = pred - T[idx]
                value = diff.abs().mean() if l1 else diff.square().mean()
                opt.zero_grad(set_to_none=True)
                value.backward()
                opt.step()
                sched.step()
                running += float(value.detach())
            history.append(running / steps_per_epoch)
            bar.set_postfix(loss=f"{history[-1]:.4g}")
        bar.close()
        weights = _weights_of(torch, net)
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)
    train_seconds = time.perf_counter() - t0
    cpu_seconds = time.process_time() - c0

    net_brdf = NetworkBRDF(weights)
    validation = {"E": None, "log_error": None, "pairs": int(validation_pairs), "seed": int(validation_seed)}
    if validation_pairs:
        validation["E"] = metrics.projected_rmse(net_brdf, brdf, n=int(validation_pairs), seed=validation_seed)
        validation["log_error"] = metrics.log_error(net_brdf, brdf, n=int(validation_pairs), seed=validation_seed)
    settings = {"hidden": list(hidden), "epochs": int(epochs), "samples": int(samples), "batch": int(batch),
                "lr": float(lr), "loss": loss, "seed": int(seed), "threads": int(threads)}
    return FitResult(weights=weights, source=provenance, loss=history[-1], validation=validation,
                     train_seconds=train_seconds, cpu_seconds=cpu_seconds, settings=settings,
                     history=history)


def describe(result: FitResult) -> str:
    """One line: parameters, loss, validation errors, time."""
    v = result.validation
    err = "" if v.get("E") is None else f", E {100 * v['E']:.2f} %, log error {v['log_error']:.4f}"
    return (f"{result.parameters} parameters, loss {result.loss:.4g}{err}, "
            f"trained in {result.train_seconds:.1f} s "
            f"({result.cpu_seconds:.1f} s CPU); source {json.dumps(result.source, sort_keys=True)}")

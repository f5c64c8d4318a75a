"""Compact neural fits of any BRDF or table (Sztrajman, Rainer, Ritschel & Weyrich 2021,
"Neural BRDF Representation and Importance Sampling"), trained with PyTorch on the CPU.

>>> from brdf import tabulate
>>> result = tabulate.fit({"model": "nbrdf", "material": "chrome"}, seed=0)
>>> result.validation                       # {"E": ..., "log_error": ..., "pairs": ..., "seed": ...}
>>> result.save("chrome.onnx")              # :mod:`brdf.tabulate.neural.onnx_export`

Parameters
----------
===============  ====================================================  =====  ==========  =================
name             meaning                                               unit   range       default
===============  ====================================================  =====  ==========  =================
hidden           widths of the ReLU hidden layers                      --     >= 1 each   (21, 21)
epochs           passes over the training pairs of the chosen restart  --     >= 1        EPOCHS
samples          training pairs (drawn once, above the horizon)        --     >= 1024     SAMPLES
batch            pairs per optimiser step                              --     >= 1        BATCH
lr               peak Adam step size (warm-up, cosine decay to 1/100)  --     > 0         LR
seed             root of the three seed streams (below)                --     >= 0        0
threads          torch threads while training                          --     >= 1        1
restarts         initial weights tried, each for ``probe_epochs``      --     >= 1        RESTARTS
probe_epochs     epochs a restart is trained before the choice         --     >= 1        PROBE_EPOCHS
uniform_fraction share of training pairs uniform on the hemispheres    --     [0, 1]      UNIFORM_FRACTION
final_fraction   share of the epochs trained on the loss with E's term --     [0, 1]      FINAL_FRACTION
time_budget_s    wall-clock cap on training (None: no cap)             s      > 0         None
===============  ====================================================  =====  ==========  =================

Method (the paper's, sec. 3 and 4, with the choices measured in docs/neural.md)
-------------------------------------------------------------------------------
* Input: the Cartesian half vector with phi_h = 0, h = (sin theta_h, 0, cos theta_h), and
  difference vector d = (sin theta_d cos phi_d, sin theta_d sin phi_d, cos theta_d), phi_d
  folded into [0, pi) by reciprocity (isotropic materials only).
* Network: ReLU hidden layers, linear last layer z, output f = exp(z) - 1 (clamped at 0 when
  evaluated; unclamped while training so that the gradient never vanishes).
* Pairs: a mixture of (theta_h, theta_d, phi_d) with theta_h = u^2 pi/2 (MERL's sqrt
  spacing: dense where specular peaks are), theta_d and phi_d uniform, below-horizon pairs
  dropped, and a share ``uniform_fraction`` of pairs uniform on both hemispheres (those the
  error E is measured on). Each pair carries its importance weight q = p_E / p_train, the
  density of E's pairs over that of the mixture in (theta_h, theta_d, phi_d): with
  Rusinkiewicz's Jacobian, dw_i dw_o = 4 cos theta_d sin theta_h sin theta_d dtheta_h
  dphi_h dtheta_d dphi_d, p_E = (4 / pi) sin theta_h sin theta_d cos theta_d on the
  above-horizon part of [0, pi/2]^2 x [0, pi). A table source is read with its own lookup,
  and pairs whose nearest bin is not measured (in any channel) are left out.
* Loss: the paper's mean |log(1 + f' cos theta_i) - log(1 + f cos theta_i)| over the batch
  and channels (:func:`brdf.tabulate.metrics.log_error_values`); in the last
  ``final_fraction`` of the epochs the square root of E^2's importance-weighted estimate on
  the batch, sum(q w^2 (Y' - Y)^2) / sum(q w^2 Y^2) with w = cos theta_i cos theta_o and Y
  the luminance (:mod:`brdf.tabulate.metrics`), is added: the log loss alone barely sees a
  specular peak, which dominates E.
* Schedule: Adam, linear warm-up over the first WARMUP of the steps from lr / 10, then a
  cosine decay to lr / 100 at the last step.
* Restarts: ``restarts`` initial weights are each trained for the first ``probe_epochs`` of
  that schedule; the one with the lowest selection error continues. The selection error
  is E estimated (with the weights q) on SELECTION_PAIRS pairs drawn like the training
  pairs from their own seed stream; it is also measured after each epoch of the chosen
  run, and the weights of the epoch with the lowest one are kept.
* Three disjoint seed streams, ``SeedSequence([seed, k])``: k = 0 the training pairs, the
  initial weights and the batch order; k = 1 the selection pairs; k = 2 the reported
  errors. The reported E and log error (:func:`brdf.tabulate.metrics.projected_rmse`,
  :func:`~brdf.tabulate.metrics.log_error`) of the network (:class:`.network.NetworkBRDF`)
  against the source are measured on ``validation_pairs`` uniform hemisphere pairs of
  stream 2, which neither trained nor chose the weights.
* Reproducible: deterministic algorithms and a fixed thread count, so two fits with the
  same arguments give identical weights on the same machine and torch build. A time
  budget is only a cap: when it stops training (recorded in ``settings["budget"]``), what
  was reached depends on the machine's speed, and the fit is no longer reproducible.

Known limits: isotropic only; the fit is smooth and can round off a specular peak narrower
than the training pairs resolve; torch is needed only here (the ``train`` extra).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from brdf import models
from brdf.models.base import BRDF
from brdf.models.halfdiff import fold_phi_d, from_halfdiff, to_halfdiff

from .. import metrics

from . import onnx_export
from .network import NetworkBRDF, net_inputs

EPOCHS = 80
SAMPLES = 1 << 19
BATCH = 1024
LR = 5e-3
HIDDEN = (21, 21)
VALIDATION_PAIRS = 1 << 18
SELECTION_PAIRS = 1 << 16
RESTARTS = 3
PROBE_EPOCHS = 6
UNIFORM_FRACTION = 0.25
FINAL_FRACTION = 0.25
#: share of the steps of the linear warm-up
WARMUP = 0.02
#: share of the box [0, pi/2]^2 x [0, pi) of (theta_h, theta_d, phi_d) drawn with theta_h =
#: u^2 pi/2 that lies above both horizons (Monte Carlo, 3.4e7 draws, +- 1e-4; checked in
#: tests/test_neural_robust.py)
ACCEPT_SQRT = 0.7517
#: the seed streams (k of ``SeedSequence([seed, k])``)
STREAMS = {"training": 0, "selection": 1, "reporting": 2}
LOSS_NAME = "mean |log(1 + f' cos theta_i) - log(1 + f cos theta_i)| over the training pairs, last epoch"

@dataclass
class FitResult:
    """A trained fit: float32 ``weights`` [W1, b1, ...] (W: (in, out)) and its record.

    ``history``: the chosen run's log loss per epoch; ``selection``: per epoch its
    selection error; ``restarts``: per restart its torch seed and selection error after
    the probe, and ``chosen`` its index."""

    weights: list
    source: dict
    loss: float
    validation: dict
    train_seconds: float
    settings: dict
    cpu_seconds: float = 0.0
    history: list = field(default_factory=list)
    selection: list = field(default_factory=list)
    restarts: list = field(default_factory=list)
    chosen: int = 0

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


def seed_stream(seed: int, stream: str) -> np.random.SeedSequence:
    """The seed sequence of ``stream`` (a key of :data:`STREAMS`) of a fit with ``seed``."""
    return np.random.SeedSequence([int(seed), STREAMS[stream]])


def density_e(theta_h, theta_d) -> np.ndarray:
    """Density in (theta_h, theta_d, phi_d in [0, pi)) of pairs uniform on both hemispheres
    (the pairs of E), (4 / pi) sin theta_h sin theta_d cos theta_d (0 below the horizons,
    which the caller excludes)."""
    return (4.0 / np.pi) * np.sin(theta_h) * np.sin(theta_d) * np.cos(theta_d)


def density_sqrt(theta_h) -> np.ndarray:
    """Density of theta_h = u^2 pi/2, theta_d, phi_d uniform, kept above the horizons."""
    with np.errstate(divide="ignore"):
        return 2.0 / (np.pi ** 2 * np.sqrt(2.0 * np.pi * np.asarray(theta_h))) / ACCEPT_SQRT


def importance_weights(theta_h, theta_d, uniform_fraction: float) -> np.ndarray:
    """q = p_E / p_train of the mixture with a share ``uniform_fraction`` of E's pairs."""
    pe = density_e(theta_h, theta_d)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = pe / ((1.0 - uniform_fraction) * density_sqrt(theta_h) + uniform_fraction * pe)
    return np.where(np.isfinite(q), q, 0.0)


@dataclass
class Pairs:
    """Training or selection pairs: net inputs ``x`` (n, 6) float32, ``cos_i``, ``cos_o``
    (n,), reference values ``f`` (n, C) and importance weights ``q`` (n,)."""

    x: np.ndarray
    cos_i: np.ndarray
    cos_o: np.ndarray
    f: np.ndarray
    q: np.ndarray
    angles: np.ndarray  # (n, 3) theta_h, theta_d, phi_d (folded)


def _draw(brdf, m, rng, uniform: bool):
    from ..tables.table import HalfAngleTable

    if uniform:
        wi, wo = metrics.random_pairs(m, seed=int(rng.integers(1 << 63)))
        th, _, td, pd = to_halfdiff(wi, wo)
        pd = fold_phi_d(pd)
        keep = np.ones(m, dtype=bool)
    else:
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
    return th[ok], td[ok], pd[ok], wi[ok, 2], wo[ok, 2], np.maximum(f[ok], 0.0)


def training_pairs(brdf: BRDF, n: int, rng: np.random.Generator,
                   uniform_fraction: float = UNIFORM_FRACTION) -> Pairs:
    """``n`` pairs: round(n * ``uniform_fraction``) uniform on both hemispheres, the rest
    with theta_h = u^2 pi/2 and theta_d, phi_d uniform, below-horizon pairs and (for a
    table) pairs whose nearest bin is not measured dropped and redrawn."""
    n_u = int(round(n * float(uniform_fraction)))
    parts = []
    for want, uniform in ((n - n_u, False), (n_u, True)):
        have = 0
        while have < want:
            m = int((want - have) * (1.0 if uniform else 1.4)) + 1024
            part = _draw(brdf, m, rng, uniform)
            parts.append(part)
            have += part[0].size
        # trim this kind to exactly ``want``
        extra = have - want
        if extra:
            last = parts.pop()
            parts.append(tuple(a[:a.shape[0] - extra] for a in last))
    th, td, pd, ci, co, f = (np.concatenate(a) for a in zip(*parts))
    return Pairs(x=net_inputs(th, td, pd).astype(np.float32), cos_i=ci, cos_o=co, f=f,
                 q=importance_weights(th, td, uniform_fraction), angles=np.stack([th, td, pd], axis=1))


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


def restart_seeds(seed: int, restarts: int) -> list[int]:
    """The torch seeds (initial weights, batch order) of the restarts of a fit with ``seed``."""
    state = seed_stream(seed, "training").spawn(int(restarts))
    return [int(s.generate_state(1, np.uint64)[0] >> np.uint64(1)) for s in state]


def initial_weights(hidden=HIDDEN, channels: int = 3, seed: int = 0, restart: int = 0) -> list:
    """The untrained weights :func:`fit` starts restart ``restart`` from with this ``seed``."""
    import torch

    torch_seed = restart_seeds(seed, restart + 1)[restart]
    return _weights_of(torch, _network(torch, tuple(int(h) for h in hidden), channels, torch_seed))


def _lum_weights(channels: int) -> np.ndarray:
    return metrics.RGB_LUMINANCE if channels == 3 else np.full(channels, 1.0 / channels)


class _Data:
    """Pairs as torch tensors with the targets of both losses."""

    def __init__(self, torch, pairs: Pairs):
        self.X = torch.from_numpy(pairs.x)
        self.C = torch.from_numpy(pairs.cos_i.astype(np.float32))[:, None]
        f = pairs.f.astype(np.float32)
        self.T = torch.log1p(torch.from_numpy(f) * self.C)
        lum = _lum_weights(f.shape[1])
        self.L = torch.from_numpy(lum.astype(np.float32))
        w = pairs.cos_i * pairs.cos_o
        y = pairs.f @ lum
        self.Y = torch.from_numpy(y.astype(np.float32))
        self.QW2 = torch.from_numpy((pairs.q * w * w).astype(np.float32))
        #: the mean of q w^2 Y^2: E^2's denominator, estimated once over all the pairs
        self.D = float(np.mean(pairs.q * (w * y) ** 2)) or 1.0
        self.n = int(self.X.shape[0])


def selection_error(torch, net, data: _Data) -> float:
    """E of the net (clamped as served) estimated on ``data`` with its weights q."""
    with torch.no_grad():
        fp = torch.clamp(torch.expm1(net(data.X).double()), min=0.0)
        fp = torch.nan_to_num(fp, nan=0.0, posinf=0.0)
        yp = fp @ data.L.double()
        qw2 = data.QW2.double()
        y = data.Y.double()
        num = float(torch.sum(qw2 * (yp - y) ** 2))
        den = float(torch.sum(qw2 * y * y))
    return math.sqrt(num / den) if den > 0 else (0.0 if num == 0 else math.inf)


class _Run:
    """One restart: net, optimiser, schedule and batch order, trained epoch by epoch."""

    def __init__(self, torch, hidden, channels, torch_seed, lr, total_steps):
        self.net = _network(torch, hidden, channels, torch_seed)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        warm = max(1, int(WARMUP * total_steps))

        def factor(step):
            if step < warm:
                return 0.1 + 0.9 * step / warm
            t = min(1.0, (step - warm) / max(1, total_steps - warm))
            return 0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * t))

        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, factor)
        self.gen = torch.Generator().manual_seed(torch_seed)
        self.history = []
        self.selection = []

    def epoch(self, torch, data: _Data, batch: int, l1: bool, e_weight: float) -> float:
        perm = torch.randperm(data.n, generator=self.gen)
        steps = max(1, data.n // batch)
        running = 0.0
        for s in range(steps):
            idx = perm[s * batch:(s + 1) * batch]
            z = self.net(data.X[idx])
            fp = torch.expm1(z)
            diff = torch.log1p(fp * data.C[idx]) - data.T[idx]
            value = diff.abs().mean() if l1 else diff.square().mean()
            total = value
            if e_weight:
                e2 = torch.mean(data.QW2[idx] * (fp @ data.L - data.Y[idx]) ** 2) / data.D
                total = value + e_weight * torch.sqrt(e2 + 1e-12)
            self.opt.zero_grad(set_to_none=True)
            total.backward()
            self.opt.step()
            self.sched.step()
            running += float(value.detach())
        self.history.append(running / steps)
        return self.history[-1]


def fit(source, hidden=HIDDEN, epochs: int = EPOCHS, samples: int = SAMPLES, seed: int = 0,
        batch: int = BATCH, lr: float = LR, threads: int = 1, progress: bool = True,
        validation_pairs: int = VALIDATION_PAIRS, validation_seed=None, loss: str = "l1",
        restarts: int = RESTARTS, probe_epochs: int = PROBE_EPOCHS,
        uniform_fraction: float = UNIFORM_FRACTION, final_fraction: float = FINAL_FRACTION,
        e_weight: float = 1.0, selection_pairs: int = SELECTION_PAIRS,
        time_budget_s: float | None = None) -> FitResult:
    """Train a neural fit of ``source`` (BRDF, spec, table or table file); see the module notes.

    ``validation_seed``: the reported errors' seed (default: the reporting stream of
    ``seed``); ``e_weight``: the weight of E's term in the final phase."""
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
    if int(seed) < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed}")
    if int(restarts) < 1 or int(probe_epochs) < 1:
        raise ValueError(f"restarts and probe_epochs: expected positive numbers, got {restarts}, {probe_epochs}")
    if not (0.0 <= uniform_fraction <= 1.0 and 0.0 <= final_fraction <= 1.0 and e_weight >= 0):
        raise ValueError("uniform_fraction and final_fraction must be in [0, 1], e_weight >= 0")
    if time_budget_s is not None and not time_budget_s > 0:
        raise ValueError(f"time_budget_s: expected a positive number of seconds, got {time_budget_s}")
    if int(selection_pairs) < 1:
        raise ValueError(f"selection_pairs: expected a positive number, got {selection_pairs}")
    l1 = loss == "l1"
    epochs, batch, restarts = int(epochs), int(batch), int(restarts)
    probe = min(int(probe_epochs), epochs) if restarts > 1 else 0
    final_from = epochs - int(round(final_fraction * epochs))
    brdf, provenance = resolve_source(source)
    t0 = time.perf_counter()
    c0 = time.process_time()
    deadline = None if time_budget_s is None else t0 + float(time_budget_s)
    pairs = training_pairs(brdf, int(samples), np.random.default_rng(seed_stream(seed, "training")),
                           uniform_fraction)
    sel_pairs = training_pairs(brdf, int(selection_pairs),
                               np.random.default_rng(seed_stream(seed, "selection")), uniform_fraction)
    channels = pairs.f.shape[1]
    seeds = restart_seeds(seed, restarts)

    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(int(threads))
    torch.use_deterministic_algorithms(True)
    hit = False
    done_epochs = 0
    try:
        data, sel = _Data(torch, pairs), _Data(torch, sel_pairs)
        total_steps = max(1, data.n // batch) * epochs
        from tqdm import tqdm

        bar = tqdm(total=epochs + (restarts - 1) * probe, desc="fit", unit="epoch", disable=not progress,
                   leave=False)

        def train(run, count):
            nonlocal hit, done_epochs
            for _ in range(count):
                if deadline is not None and time.perf_counter() >= deadline:
                    hit = True
                    return
                e = len(run.history)
                run.epoch(torch, data, batch, l1, e_weight if e >= final_from else 0.0)
                run.selection.append(selection_error(torch, run.net, sel))
                if run.selection[-1] <= min(run.selection):
                    run.best = (len(run.selection) - 1, _weights_of(torch, run.net))
                done_epochs += 1
                bar.update(1)
                bar.set_postfix(loss=f"{run.history[-1]:.4g}", E=f"{run.selection[-1]:.4f}")

        runs = []
        for r, s in enumerate(seeds):
            run = _Run(torch, hidden, channels, s, lr, total_steps)
            runs.append(run)
            train(run, probe if restarts > 1 else epochs)
            if hit:
                break
        probed = [r for r in runs if r.selection]
        if not probed:  # the budget ran out before one epoch: keep the first run's start
            chosen = 0
            runs[0].best = (-1, _weights_of(torch, runs[0].net))
        else:
            chosen = min(range(len(probed)), key=lambda i: (probed[i].selection[-1], i))
        run = runs[chosen]
        record = [{"restart": i, "torch_seed": seeds[i],
                   "selection_E": (r.selection[probe - 1] if restarts > 1 and len(r.selection) >= probe
                                   else (r.selection[-1] if r.selection else None))}
                  for i, r in enumerate(runs)]
        if not hit:
            train(run, epochs - len(run.history))
        bar.close()
        best_epoch, weights = run.best
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det)
    train_seconds = time.perf_counter() - t0
    cpu_seconds = time.process_time() - c0

    net_brdf = NetworkBRDF(weights)
    report_seed = ([int(seed), STREAMS["reporting"]] if validation_seed is None else validation_seed)
    validation = {"E": None, "log_error": None, "pairs": int(validation_pairs), "seed": report_seed,
                  "selection_E": run.selection[best_epoch] if run.selection else None}
    if validation_pairs:
        validation["E"] = metrics.projected_rmse(net_brdf, brdf, n=int(validation_pairs), seed=report_seed)
        validation["log_error"] = metrics.log_error(net_brdf, brdf, n=int(validation_pairs), seed=report_seed)
    settings = {"hidden": list(hidden), "epochs": epochs, "samples": int(samples), "batch": batch,
                "lr": float(lr), "loss": loss, "seed": int(seed), "threads": int(threads),
                "restarts": restarts, "probe_epochs": probe, "uniform_fraction": float(uniform_fraction),
                "final_fraction": float(final_fraction), "e_weight": float(e_weight),
                "selection_pairs": int(selection_pairs), "chosen_restart": chosen,
                "kept_epoch": best_epoch + 1,
                "budget": {"time_budget_s": time_budget_s, "hit": hit, "epochs_trained": done_epochs}}
    history = run.history
    return FitResult(weights=weights, source=provenance,
                     loss=history[best_epoch] if history else float("nan"), validation=validation,
                     train_seconds=train_seconds, cpu_seconds=cpu_seconds, settings=settings,
                     history=list(history), selection=list(run.selection), restarts=record, chosen=chosen)


def describe(result: FitResult) -> str:
    """One line: parameters, loss, validation errors, time."""
    v = result.validation
    err = "" if v.get("E") is None else f", E {100 * v['E']:.2f} %, log error {v['log_error']:.4f}"
    return (f"{result.parameters} parameters, loss {result.loss:.4g}{err}, "
            f"trained in {result.train_seconds:.1f} s "
            f"({result.cpu_seconds:.1f} s CPU); source {json.dumps(result.source, sort_keys=True)}")

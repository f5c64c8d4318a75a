"""Neural fits beyond the benchmark set (brdf.tabulate.neural.fit): fits of tables baked
from analytic models with parameters drawn anew on every run, the importance weights of
the training pairs against an independent Monte Carlo, the three seed streams, the choice
among restarts by selection error, and the time budget.

The fits here are reduced in size (hidden 21,21, a few epochs, 2^16 pairs) so that the file
runs in well under three minutes on a busy two-core machine; the full-size figures (every
packaged material and random analytic tables at the default settings) are measured by
``tools/neural_robust_report.py`` and written in docs/neural.md. A longer check at the default
size runs with ``BRDF_SLOW_TESTS=1``.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("torch")

from brdf import models, tabulate  # noqa: E402
from brdf.models.halfdiff import fold_phi_d, from_halfdiff, to_halfdiff  # noqa: E402
from brdf.tabulate import metrics  # noqa: E402
from brdf.tabulate.neural import fit as nfit  # noqa: E402

#: reduced fits (12 epochs: a check that a fit generalises, not the product's 5 % target,
#: which the opt-in full-size test below asserts). E of 57 reduced fits of random tables of
#: :func:`random_spec` at these settings (docs/neural.md, section "Robust fits"): median
#: 2.4 %, worst 18.6 %, the tail all sharp Cook-Torrance lobes (m 0.06-0.14) of silver and
#: copper. The bound is about twice the worst, so that a new draw each run does not fail
#: by chance.
REDUCED = dict(hidden=(21, 21), epochs=12, samples=1 << 17, restarts=2, probe_epochs=2,
               selection_pairs=1 << 14, validation_pairs=1 << 17, progress=False)
REDUCED_E_BOUND = 0.35
REDUCED_LOG_BOUND = 0.02
#: a small table keeps the bake short; its own lookup is the fit's reference
SHAPE = (45, 45, 90)
CONDUCTORS = ["Au", "Cu", "Ag", "Al"]


def random_spec(rng: np.random.Generator) -> dict:
    """An analytic material with parameters drawn from ``rng``: GGX (alpha 0.02-0.6, a
    conductor by name or by eta/k) plus a Lambert part, Cook-Torrance, or Oren-Nayar."""
    kind = rng.integers(3)
    albedo = [round(float(a), 3) for a in rng.uniform(0.0, 0.5, 3)]
    if kind == 0:
        alpha = round(float(np.exp(rng.uniform(np.log(0.02), np.log(0.6)))), 4)
        lobe = {"model": "microfacet", "alpha": alpha, "distribution": "ggx"}
        if rng.random() < 0.5:
            lobe["ior"] = str(rng.choice(CONDUCTORS))
        else:
            lobe["eta"] = [round(float(e), 3) for e in rng.uniform(0.1, 2.0, 3)]
            lobe["k"] = [round(float(k), 3) for k in rng.uniform(1.0, 5.0, 3)]
        return {"model": "sum", "terms": [{"model": "lambert", "albedo": albedo}, lobe]}
    if kind == 1:
        m = round(float(np.exp(rng.uniform(np.log(0.05), np.log(0.5)))), 4)
        return {"model": "cook-torrance", "ks": round(float(rng.uniform(0.3, 1.0)), 3),
                "rho": round(float(rng.uniform(0.0, 0.5)), 3), "m": [m], "ior": str(rng.choice(CONDUCTORS))}
    return {"model": "oren-nayar", "albedo": [round(float(a), 3) for a in rng.uniform(0.1, 0.9, 3)],
            "sigma": round(float(rng.uniform(0.0, 1.2)), 3)}


def _draw():
    """A new spec and seed each run (an unseeded generator); both go into assert messages."""
    rng = np.random.default_rng()
    return random_spec(rng), int(rng.integers(1 << 31))


# -- the pairs and their weights -------------------------------------------------------------
def test_accept_sqrt_by_independent_monte_carlo():
    """ACCEPT_SQRT: the share of theta_h = u^2 pi/2, theta_d, phi_d uniform draws above both
    horizons, counted afresh with brdf.models.halfdiff (2^21 draws: +- 3e-4 at 1 sigma)."""
    rng = np.random.default_rng(123)
    u = rng.random((1 << 21, 3))
    wi, wo = from_halfdiff(u[:, 0] ** 2 * np.pi / 2, 0.0, u[:, 1] * np.pi / 2, u[:, 2] * np.pi)
    share = np.mean((wi[:, 2] > 1e-6) & (wo[:, 2] > 1e-6))
    assert abs(share - nfit.ACCEPT_SQRT) < 1.5e-3


@pytest.mark.parametrize("uniform_fraction", [0.0, 0.25, 1.0])
def test_weighted_training_pairs_estimate_means_over_e_pairs(uniform_fraction):
    """With q = p_E / p_train, the q-weighted mean of a function over training pairs is its
    mean over pairs uniform on both hemispheres (drawn independently by metrics), and the
    mean of q is 1."""
    lam = models.from_spec({"model": "lambert", "albedo": 0.5})
    pairs = nfit.training_pairs(lam, 1 << 20, np.random.default_rng(5), uniform_fraction)
    th, td, pd = pairs.angles.T

    def g(th, td, pd):
        return np.cos(th) ** 3 * (1 + np.sin(pd)) * np.cos(td) ** 2

    wi, wo = metrics.random_pairs(1 << 20, seed=77)
    uth, _, utd, upd = to_halfdiff(wi, wo)
    want = np.mean(g(uth, utd, fold_phi_d(upd)))
    assert np.mean(pairs.q) == pytest.approx(1.0, abs=0.01)
    assert np.mean(pairs.q * g(th, td, pd)) == pytest.approx(want, rel=0.01)
    # the cosines stored are those of the pairs' directions
    wi, wo = from_halfdiff(th[:1000], 0.0, td[:1000], pd[:1000])
    np.testing.assert_allclose(pairs.cos_i[:1000] * pairs.cos_o[:1000], wi[:, 2] * wo[:, 2], rtol=1e-9,
                               atol=1e-12)


# -- seed streams, selection, budget -----------------------------------------------------------
SMALL = dict(hidden=(8, 8), epochs=3, samples=1 << 13, restarts=2, probe_epochs=1, selection_pairs=1 << 12,
             validation_pairs=1 << 12, progress=False)
LAMBERT = {"model": "lambert", "albedo": [0.2, 0.5, 0.8]}


@pytest.fixture(scope="module")
def small_fit():
    return nfit.fit(LAMBERT, seed=3, **SMALL)


def _reporting_angles(seed, n):
    """The pairs metrics.projected_rmse draws for ``seed`` (its documented batching)."""
    out = []
    done = 0
    batch = 1 << 18
    for s in np.random.SeedSequence(seed).spawn((n + batch - 1) // batch):
        m = min(batch, n - done)
        wi, wo = metrics.random_pairs(m, seed=s)
        th, _, td, pd = to_halfdiff(wi, wo)
        out.append(np.stack([th, td, fold_phi_d(pd)], axis=1))
        done += m
    return np.concatenate(out)


def test_training_selection_and_reporting_pairs_are_disjoint(small_fit):
    seed = 3
    src = models.from_spec(LAMBERT)
    train = nfit.training_pairs(src, SMALL["samples"], np.random.default_rng(nfit.seed_stream(seed, "training")))
    select = nfit.training_pairs(src, SMALL["selection_pairs"],
                                 np.random.default_rng(nfit.seed_stream(seed, "selection")))
    report_seed = small_fit.validation["seed"]
    report = _reporting_angles(report_seed, SMALL["validation_pairs"])
    sets = [set(map(tuple, a.round(12))) for a in (train.angles, select.angles, report)]
    assert not sets[0] & sets[1] and not sets[0] & sets[2] and not sets[1] & sets[2]
    assert report_seed == [seed, nfit.STREAMS["reporting"]]
    # the reported E is E on the reporting pairs, re-measured independently
    net = small_fit.brdf()
    assert small_fit.validation["E"] == pytest.approx(
        metrics.projected_rmse(net, src, n=SMALL["validation_pairs"], seed=report_seed), rel=1e-12)
    # a fit's streams differ from another seed's
    other = nfit.training_pairs(src, 64, np.random.default_rng(nfit.seed_stream(seed + 1, "training")))
    assert not set(map(tuple, other.angles.round(12))) & sets[0]


def test_selection_chooses_the_restart_with_the_lowest_selection_error(small_fit):
    errors = [r["selection_E"] for r in small_fit.restarts]
    assert len(errors) == 2 and all(e is not None and np.isfinite(e) for e in errors)
    assert errors[small_fit.chosen] == min(errors)
    assert small_fit.settings["chosen_restart"] == small_fit.chosen
    seeds = nfit.restart_seeds(3, 2)
    assert [r["torch_seed"] for r in small_fit.restarts] == seeds and seeds[0] != seeds[1]
    # the kept weights' selection error, recomputed with numpy's network on the selection
    # pairs and the weights q, is the one recorded, and the lowest of the chosen run's epochs
    src = models.from_spec(LAMBERT)
    sel = nfit.training_pairs(src, SMALL["selection_pairs"], np.random.default_rng(nfit.seed_stream(3, "selection")))
    th, td, pd = sel.angles.T
    fp = small_fit.brdf().eval_angles(th, td, pd)
    w = sel.cos_i * sel.cos_o
    y, yp = sel.f @ metrics.RGB_LUMINANCE, fp @ metrics.RGB_LUMINANCE
    e = np.sqrt(np.sum(sel.q * (w * (yp - y)) ** 2) / np.sum(sel.q * (w * y) ** 2))
    assert small_fit.validation["selection_E"] == pytest.approx(e, rel=1e-3)
    assert small_fit.validation["selection_E"] == min(small_fit.selection)
    assert len(small_fit.selection) == SMALL["epochs"]


def test_selection_with_two_restarts_differs_from_each_restart_alone():
    """The two restarts start from different initial weights (their seeds come from the
    training stream), so their probe errors differ."""
    r = nfit.fit(LAMBERT, seed=11, **{**SMALL, "epochs": 2})
    a, b = (x["selection_E"] for x in r.restarts)
    assert a != b


def test_a_fit_is_deterministic_with_restarts(small_fit):
    again = nfit.fit(LAMBERT, seed=3, **SMALL)
    for x, y in zip(small_fit.weights, again.weights):
        np.testing.assert_array_equal(x, y)
    assert again.restarts == small_fit.restarts and not again.settings["budget"]["hit"]


def test_time_budget_stops_early_and_is_recorded(tmp_path):
    from brdf.tabulate.neural.onnx_export import read_metadata

    r = nfit.fit(LAMBERT, seed=0, time_budget_s=1e-6, **{**SMALL, "epochs": 50})
    budget = r.settings["budget"]
    assert budget["hit"] is True and budget["time_budget_s"] == 1e-6
    assert budget["epochs_trained"] < 50 + SMALL["probe_epochs"]
    assert np.isfinite(r.validation["E"])  # the best weights so far are a usable fit
    path = tmp_path / "b.onnx"
    r.save(path)
    training = json.loads(read_metadata(path)["training"])
    assert training["budget"]["hit"] is True


def test_a_budget_that_is_not_reached_changes_nothing(small_fit):
    r = nfit.fit(LAMBERT, seed=3, time_budget_s=3600.0, **SMALL)
    assert r.settings["budget"]["hit"] is False
    for x, y in zip(small_fit.weights, r.weights):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("bad", [dict(restarts=0), dict(probe_epochs=0), dict(time_budget_s=0),
                                 dict(uniform_fraction=1.5), dict(final_fraction=-0.1), dict(seed=-1)])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError):
        nfit.fit(LAMBERT, **{**SMALL, **bad})


# -- materials it was not tuned on -------------------------------------------------------------
@pytest.mark.parametrize("run", range(3))
def test_reduced_fit_of_a_random_analytic_table(run):
    spec, seed = _draw()
    table = tabulate.bake(spec, shape=SHAPE, error_pairs=0)
    r = nfit.fit(table, seed=seed, **REDUCED)
    e, le = r.validation["E"], r.validation["log_error"]
    what = f"spec {json.dumps(spec)}, seed {seed}: E {e:.4f}, log error {le:.4f}"
    print(what)
    assert e <= REDUCED_E_BOUND, what
    assert le <= REDUCED_LOG_BOUND, what


@pytest.mark.skipif(os.environ.get("BRDF_SLOW_TESTS") != "1",
                    reason="full-size fit (minutes); set BRDF_SLOW_TESTS=1 (figures in docs/neural.md)")
def test_default_fit_of_a_random_analytic_table_meets_the_targets():
    spec, seed = _draw()
    table = tabulate.bake(spec, error_pairs=0)
    r = nfit.fit(table, seed=seed, progress=False)
    e, le = r.validation["E"], r.validation["log_error"]
    what = f"spec {json.dumps(spec)}, seed {seed}: E {e:.4f}, log error {le:.4f}"
    assert e <= 0.05 and le <= 0.02, what


def test_cli_fit_restarts_and_time_budget(tmp_path):
    from brdf.service.cli import main
    from brdf.tabulate.neural.onnx_export import read_metadata

    src = tmp_path / "lam.json"
    src.write_text(json.dumps({"id": "lam", "spec": LAMBERT}))
    out = tmp_path / "lam.onnx"
    common = ["--hidden", "4,4", "--epochs", "2", "--samples", "4096"]
    assert main(["fit", str(src), "-o", str(out), *common, "--restarts", "1", "--time-budget", "1e-6"]) == 0
    training = json.loads(read_metadata(out)["training"])
    assert training["restarts"] == 1 and training["budget"]["hit"] is True
    assert main(["fit", str(src), "-o", str(tmp_path / "x.onnx"), *common, "--restarts", "0"]) == 2
    assert main(["fit", str(src), "-o", str(tmp_path / "x.onnx"), *common, "--time-budget", "0"]) == 2

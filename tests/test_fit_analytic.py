"""Analytic fits (brdf.tabulate.fit_analytic): parameters recovered from sources whose
parameters are known, independence of the stated error, and ``brdf fit-analytic``.

Small pair counts keep each fit to a few seconds; the tolerances are stated per test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from brdf import models
from brdf.tabulate import metrics
from brdf.tabulate.fit_analytic import (MAX_LOBES, MODELS, AnalyticFit, error_seed, fit_analytic,
                                        fit_seed_sequence, fitting_pairs)
from brdf.tabulate.tables.bake import bake

pytest.importorskip("scipy")

QUICK = dict(pairs=1 << 13, error_pairs=1 << 15, starts=2)
DIFFUSE = [0.3, 0.2, 0.1]
GGX_SOURCE = {"model": "sum",
              "terms": [{"model": "lambert", "albedo": DIFFUSE},
                        {"model": "microfacet", "alpha": 0.2, "eta": 1.5, "k": 0.0}],
              "scales": [1.0, [0.9, 0.7, 0.5]]}


def _lobe(spec, j=1):
    return spec["terms"][j], np.asarray(spec["scales"][j], dtype=float)


# -- parameters recovered ------------------------------------------------------------------
def test_recovers_ggx_and_its_colours_from_the_model_itself():
    """Lambert + GGX alpha 0.2 fitted by the same form: every parameter to 1 %, E ~ 0."""
    fit = fit_analytic(GGX_SOURCE, "microfacet", **QUICK)
    lobe, scale = _lobe(fit.spec)
    assert lobe["alpha"] == pytest.approx(0.2, rel=0.01)
    assert lobe["eta"] == pytest.approx(1.5, rel=0.01)
    assert np.allclose(scale, [0.9, 0.7, 0.5], rtol=0.01)
    assert np.allclose(fit.spec["terms"][0]["albedo"], DIFFUSE, rtol=0.01)
    assert fit.error < 1e-3


def test_recovers_ggx_from_a_table_baked_from_it():
    """From a 32 x 32 x 64 bake (whose own E against the model is stated in its header):
    alpha within 10 %, the diffuse albedo within 0.03, and E within twice the bake's E
    plus 1 % (the fit cannot see the model through the table's interpolation)."""
    table = bake(GGX_SOURCE, shape=(32, 32, 64), error_pairs=1 << 16)
    fit = fit_analytic(table, "microfacet", **QUICK)
    lobe, _ = _lobe(fit.spec)
    assert lobe["alpha"] == pytest.approx(0.2, rel=0.10)
    assert np.allclose(fit.spec["terms"][0]["albedo"], DIFFUSE, atol=0.03)
    against_model = metrics.projected_rmse(models.from_spec(fit.spec), models.from_spec(GGX_SOURCE),
                                           n=1 << 16, seed=5)
    assert against_model < 2 * float(table.error["value"]) + 0.01


@pytest.mark.parametrize("model, source, check", [
    ("ward", {"model": "ward", "rho_d": [0.2, 0.3, 0.4], "rho_s": [0.1, 0.08, 0.06],
              "alpha_x": 0.15, "alpha_y": 0.15},
     lambda s: (s["model"] == "ward" and s["alpha_x"] == pytest.approx(0.15, rel=0.01)
                and np.allclose(s["rho_d"], [0.2, 0.3, 0.4], rtol=0.01)
                and np.allclose(s["rho_s"], [0.1, 0.08, 0.06], rtol=0.02))),
    ("ashikhmin-shirley", {"model": "sum", "terms": [
        {"model": "lambert", "albedo": [0.4, 0.3, 0.2]},
        {"model": "ashikhmin-shirley", "rd": 0.0, "rs": 0.2, "nu": 60.0, "nv": 60.0}],
        "scales": [1.0, [0.5, 0.4, 0.3]]},
     lambda s: (s["terms"][1]["nu"] == pytest.approx(60.0, rel=0.02) and s["terms"][1]["rd"] == 0.0
                and np.allclose(s["terms"][0]["albedo"], [0.4, 0.3, 0.2], rtol=0.02)
                and np.allclose(np.multiply(s["scales"][1], s["terms"][1]["rs"]), [0.1, 0.08, 0.06],
                                rtol=0.03))),
    ("cook-torrance", {"model": "sum", "terms": [
        {"model": "lambert", "albedo": 0.25},
        {"model": "cook-torrance", "ks": 1.0, "ka": 0.0, "rho": 0.0, "m": [0.25], "weights": [1.0],
         "eta": 1.8, "k": 0.0}], "scales": [1.0, 0.6]},
     lambda s: (s["terms"][1]["m"][0] == pytest.approx(0.25, rel=0.01)
                and np.allclose(s["terms"][0]["albedo"], 0.25, rtol=0.01)
                and np.allclose(s["scales"][1], 0.6, rtol=0.03))),
])
def test_recovers_the_parameters_of_each_models_own_form(model, source, check):
    """A source in the fitted form: shape to 1-2 %, colours to 2-3 % (eta trades a little
    against the scale), E ~ 0."""
    fit = fit_analytic(source, model, **QUICK)
    assert check(fit.spec), fit.spec
    assert fit.error < 0.01


def test_two_lobes_recover_both_lobes_whichever_order():
    """Lambert + GGX 0.05 + GGX 0.35: the two alphas to 5 %, each lobe's scale to 10 %."""
    source = {"model": "sum", "terms": [{"model": "lambert", "albedo": 0.2},
                                        {"model": "microfacet", "alpha": 0.35, "eta": 1.5, "k": 0.0},
                                        {"model": "microfacet", "alpha": 0.05, "eta": 1.5, "k": 0.0}],
              "scales": [1.0, 2.0, 0.5]}
    fit = fit_analytic(source, "microfacet", lobes=2, pairs=1 << 13, error_pairs=1 << 15, starts=2)
    lobes = sorted((fit.spec["terms"][j]["alpha"], float(np.mean(fit.spec["scales"][j]))) for j in (1, 2))
    assert lobes[0][0] == pytest.approx(0.05, rel=0.05) and lobes[1][0] == pytest.approx(0.35, rel=0.05)
    assert lobes[0][1] == pytest.approx(0.5, rel=0.10) and lobes[1][1] == pytest.approx(2.0, rel=0.10)
    assert fit.error < 0.01


def test_every_model_and_lobe_count_gives_a_loadable_spec_with_its_colours():
    """One lobe on a coloured source: a spec models.from_spec builds, with the source's
    channel order (red the largest diffuse channel)."""
    for model in MODELS:
        fit = fit_analytic(GGX_SOURCE, model, pairs=1 << 11, error_pairs=1 << 12, starts=1, max_nfev=5)
        brdf = models.from_spec(fit.spec)
        f = brdf.eval(np.array([[0.3, 0.2, 0.9]]), np.array([[-0.5, 0.1, 0.8]]))[0]
        assert f[0] > f[1] > f[2] > 0, (model, fit.spec)
        assert fit.starts == 1 and len(fit.start_losses) == 1 and fit.seconds >= 0


def test_spectral_source_gives_a_spectral_fit():
    source = {"model": "sum", "wavelengths": [450.0, 550.0, 650.0, 750.0],
              "terms": [{"model": "lambert", "albedo": [0.1, 0.2, 0.3, 0.4]},
                        {"model": "microfacet", "alpha": 0.3, "eta": 1.5, "k": 0.0}]}
    fit = fit_analytic(source, "microfacet", pairs=1 << 12, error_pairs=1 << 14, starts=1)
    assert fit.spec["wavelengths"] == [450.0, 550.0, 650.0, 750.0]
    assert models.from_spec(fit.spec).channels == 4
    assert np.allclose(fit.spec["terms"][0]["albedo"], [0.1, 0.2, 0.3, 0.4], rtol=0.02)


# -- the stated error ---------------------------------------------------------------------
def test_fitting_and_error_pairs_come_from_independent_streams():
    """No direction of the error's pairs is among the fitting pairs; each is repeatable."""
    wi, wo, w = fitting_pairs(1 << 12, seed=7)
    again = fitting_pairs(1 << 12, seed=7)
    assert np.array_equal(wi, again[0]) and np.array_equal(w, again[2])
    assert not np.array_equal(wi, fitting_pairs(1 << 12, seed=8)[0])
    assert np.all(w > 0) and np.all(wi[:, 2] > 0) and np.all(wo[:, 2] > 0)
    # projected_rmse(seed=s) draws batch k from SeedSequence(s).spawn(...)[k]
    child = np.random.SeedSequence(error_seed(7)).spawn(1)[0]
    ei, eo = metrics.random_pairs(1 << 12, seed=child)
    fit_rows = {tuple(r) for r in np.round(np.hstack([wi, wo]), 12)}
    assert not any(tuple(r) in fit_rows for r in np.round(np.hstack([ei, eo]), 12))
    assert not set(np.round(wo[:, 2], 12)) & set(np.round(eo[:, 2], 12))
    # and the streams differ in their entropy, not by chance
    assert fit_seed_sequence(7).entropy != np.random.SeedSequence(error_seed(7)).entropy
    assert error_seed(7) != error_seed(8)


def test_importance_weights_estimate_the_uniform_mean():
    """mean(w g) over the fitting pairs estimates the mean of g over uniform pairs. For
    g = f cos theta_i cos theta_o of a sharp GGX lobe that mean is
    (2 pi)^-1 int_0^1 a(mu) mu dmu, a the directional albedo: by Gauss-Legendre over
    mu = cos theta_o, a from the model's importance sampler (2^14 samples each; its own
    error ~0.1 %). Agreement within 2 % (the estimate's spread over seeds is ~0.5 %)."""
    brdf = models.from_spec({"model": "microfacet", "alpha": 0.05, "eta": 1.5, "k": 0.0})
    wi, wo, w = fitting_pairs(1 << 16, seed=1)
    estimate = np.mean(w * brdf.eval(wi, wo)[:, 1] * wi[:, 2] * wo[:, 2])
    x, q = np.polynomial.legendre.leggauss(24)
    mu = 0.5 * (x + 1.0)
    views = np.column_stack([np.sqrt(1.0 - mu ** 2), np.zeros_like(mu), mu])
    a = brdf.albedo(views, n=1 << 14)[:, 1]
    reference = np.sum(0.5 * q * a * mu) / (2 * np.pi)
    assert estimate == pytest.approx(reference, rel=0.02)
    # and a smooth case in closed form: mean of cos theta_i cos theta_o is 1/4
    assert np.mean(w * wi[:, 2] * wo[:, 2]) == pytest.approx(0.25, rel=0.01)


def test_stated_error_is_the_metric_on_its_own_seed_and_not_optimistic():
    """The stated E is projected_rmse of the written spec on the stated seed, and is not
    below fresh re-measurements: with 2^15 error pairs their spread (std over 6 fresh
    seeds) is a few percent of E, so E >= mean(fresh) - 4 std (the statistical margin)."""
    source = models.from_spec({"model": "oren-nayar", "albedo": 0.7, "sigma": 0.5})
    fit = fit_analytic(source, "ward", **QUICK)
    assert fit.error == metrics.projected_rmse(models.from_spec(fit.spec), source, n=QUICK["error_pairs"],
                                               seed=error_seed(0))
    fresh = [metrics.projected_rmse(models.from_spec(fit.spec), source, n=QUICK["error_pairs"],
                                    seed=1000 + k) for k in range(6)]
    assert fit.error > 0.005  # a Lambert + Ward lobe cannot be Oren-Nayar: E is not trivial
    assert fit.error >= np.mean(fresh) - 4 * np.std(fresh)
    meta = fit.metadata
    assert meta["error"] == fit.error and meta["metric"] == metrics.METRIC_NAME
    assert meta["error_seed"] == error_seed(0) and meta["error_pairs"] == QUICK["error_pairs"]


# -- bad input ----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, field", [
    (dict(model="phong"), "model"),
    (dict(model="microfacet", lobes=0), "lobes"),
    (dict(model="microfacet", lobes=MAX_LOBES + 1), "lobes"),
    (dict(model="microfacet", lobes=1.5), "lobes"),
    (dict(model="microfacet", pairs=10), "pairs"),
    (dict(model="microfacet", starts=0), "starts"),
    (dict(model="microfacet", loss="l3"), "loss"),
])
def test_bad_arguments_raise_value_error(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        fit_analytic(GGX_SOURCE, **kwargs)


def test_a_black_source_is_refused():
    with pytest.raises(ValueError, match="^source:"):
        fit_analytic({"model": "lambert", "albedo": 0.0}, "microfacet", **QUICK)


# -- the command line -----------------------------------------------------------------------
def _brdf(capsys, *args):
    """``brdf ARGS`` in this process: (exit status, stderr)."""
    from brdf.service.cli import main

    capsys.readouterr()
    try:
        rc = main(list(args))
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    return rc, capsys.readouterr().err


def test_cli_writes_a_loadable_spec_with_its_fit(tmp_path, capsys):
    material = tmp_path / "ggx.json"
    material.write_text(json.dumps({"id": "ggx", "spec": GGX_SOURCE}))
    out = tmp_path / "fit.json"
    rc, err = _brdf(capsys, "fit-analytic", str(material), "--model", "microfacet", "--pairs", "4096",
                    "--error-pairs", "16384", "--starts", "1", "-o", str(out))
    assert rc == 0, err
    assert err.startswith(f"wrote {out}: microfacet x 1 lobe, E = ")
    doc = json.loads(out.read_text())
    assert doc["fit"]["model"] == "microfacet" and doc["fit"]["lobes"] == 1
    assert doc["fit"]["metric"] == metrics.METRIC_NAME and doc["fit"]["error_pairs"] == 16384
    assert doc["fit"]["source"] == GGX_SOURCE
    brdf = models.from_spec(out.read_text())  # the file itself, "fit" block and all
    plain = models.from_spec({k: v for k, v in doc.items() if k != "fit"})
    wi, wo = metrics.random_pairs(256, seed=3)
    assert np.array_equal(brdf.eval(wi, wo), plain.eval(wi, wo))
    measured = metrics.projected_rmse(brdf, models.from_spec(GGX_SOURCE), n=16384, seed=doc["fit"]["error_seed"])
    assert doc["fit"]["error"] == pytest.approx(measured, rel=1e-12)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


@pytest.mark.parametrize("args, needle", [
    (["gold", "--model", "phong"], "--model"),
    (["gold", "--model", "ward", "--lobes", "0"], "--lobes"),
    (["gold", "--model", "ward", "--lobes", "5"], "--lobes"),
    (["gold", "--model", "ward", "--lobes", "two"], "--lobes"),
    (["no-such-material", "--model", "ward"], "no-such-material"),
    (["missing.json", "--model", "ward"], "missing.json"),
    (["gold", "--model", "ward", "-o", "x.txt"], "-o/--out"),
    (["gold", "--model", "ward", "--seed", "-1"], "--seed"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, args, needle):
    rc, err = _brdf(capsys, "fit-analytic", "--pairs", "1024", "--starts", "1",
                    "-o", str(tmp_path / "x.json"), *args)  # a later -o in args wins
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], err
    assert not (tmp_path / "x.json").exists()


def test_result_type():
    assert set(AnalyticFit.__dataclass_fields__) >= {"spec", "error", "fit_loss", "seconds", "starts"}

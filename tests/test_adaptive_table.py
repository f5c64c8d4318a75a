"""Adaptive half-angle tables (tabulate.tables.adaptive): a grid chosen from an error target.

What is proven:

* the returned table's E, re-measured here on fresh pairs (another seed, 2^20 pairs, the
  project's metric), is within the target;
* a smooth model (Lambert + GGX copper, alpha 0.3) needs fewer bytes than the MERL grid's
  proportions (n x n x 2n, sqrt theta_h, the smallest n reaching the same E, found here by
  a scan of n) and far fewer than the 90 x 90 x 180 grid itself, whose E is lower;
* a sharp model (GGX alpha 0.05) gets more theta_h bins than a rough one (alpha 0.3) at the
  same target: the search adapts to the material;
* the EXR round trip keeps shape, mapping, values and the search record; the sampler passes
  the chi-square test (tests/chi2.py) on an adaptive table with unequal axes;
* a target no grid reaches, a target outside (0, 1), or one given with a shape, is a clear
  ValueError; ``brdf bake --max-error`` bakes, and exits 2 with one line on bad values.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from brdf import models, tabulate
from brdf.service.cli import main
from brdf.tabulate import metrics
from brdf.tabulate.tables.adaptive import adaptive_bake, table_bytes
from brdf.tabulate.tables.table import MERL_SHAPE

from chi2 import chi2_test

CU = {"eta": [0.27, 0.68, 1.22], "k": [3.6, 2.6, 2.3]}
ROUGH = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, **CU}
SHARP = {"model": "microfacet", "distribution": "ggx", "alpha": 0.05, **CU}
SMOOTH = {"model": "sum", "terms": [{"model": "lambert", "albedo": 0.3}, ROUGH]}
TARGET = 0.02


@pytest.fixture(scope="module")
def rough():
    return adaptive_bake(ROUGH, TARGET)


def test_error_within_target_on_fresh_pairs(rough):
    r = rough.adaptive
    assert r.error <= TARGET and r.pairs == 1 << 20
    assert rough.error["value"] == r.error and rough.error["adaptive"]["max_error"] == TARGET
    fresh = metrics.projected_rmse(rough, models.from_spec(ROUGH), n=1 << 20, seed=4242)
    assert fresh <= TARGET, f"{r.shape} {r.theta_h}: confirmed {r.error}, fresh pairs {fresh}"
    # the record says what was chosen
    assert rough.shape == r.shape and rough.theta_h == r.theta_h and r.theta_d == "linear"
    assert r.bytes == table_bytes(r.shape, 3)
    assert any(h["shape"] == list(r.shape) and h.get("confirmed_error") == r.error for h in r.history)
    assert all(8 <= n <= 256 for n in r.shape)


def test_sharp_model_gets_more_theta_h_bins(rough):
    sharp = adaptive_bake(SHARP, TARGET, pairs=1 << 18, search_pairs=1 << 16)  # fewer pairs: adaptivity only
    assert sharp.adaptive.error <= TARGET
    assert sharp.shape[0] > rough.shape[0], (sharp.adaptive.shape, rough.adaptive.shape)


def test_smooth_model_needs_far_fewer_bytes_than_the_merl_grid():
    target = 0.01
    brdf = models.from_spec(SMOOTH)
    table = adaptive_bake(brdf, target, pairs=1 << 18, search_pairs=1 << 16)
    assert table.adaptive.error <= target
    # the MERL grid's proportions, scaled to the same E
    for n in range(12, 91, 4):
        merl_like = tabulate.bake(brdf, shape=(n, n, 2 * n), theta_h="sqrt", error_pairs=0)
        if metrics.projected_rmse(merl_like, brdf, n=1 << 18, seed=77) <= target:
            break
    else:
        pytest.fail("no n x n x 2n grid up to 90 reaches the target")
    assert table.adaptive.bytes * 3 <= table_bytes(merl_like.shape, 3), (table.shape, merl_like.shape)
    assert table.adaptive.bytes * 100 <= table_bytes(MERL_SHAPE, 3), table.shape


def test_exr_round_trip_keeps_the_axes(rough, tmp_path):
    assert len(set(rough.shape)) > 1
    path = tmp_path / "rough.exr"
    rough.save(path)
    back = tabulate.load(path)
    assert back.shape == rough.shape and back.theta_h == rough.theta_h
    np.testing.assert_array_equal(back.values, rough.values.astype(np.float32))
    assert back.error["adaptive"] == json.loads(json.dumps(rough.error["adaptive"]))
    assert back.error["value"] == rough.adaptive.error
    wi, wo = metrics.random_pairs(4096, seed=5)
    np.testing.assert_allclose(back.eval(wi, wo), rough.eval(wi, wo), rtol=1e-6, atol=1e-7)


def test_sampling_chi2_on_unequal_axes(rough):
    assert len(set(rough.shape)) > 1
    for theta, seed in ((0.0, 1), (60.0, 2)):
        t, p = np.radians(theta), np.radians(20.0)
        wo = np.array([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])
        r = chi2_test(rough, wo, 200_000, seed=seed, order=7, max_sub=256)
        assert r.passed(0.005), f"{rough.shape} at theta_o={theta}:\n" + r.report(0.005)


def test_unreachable_target_names_the_best_error():
    with pytest.raises(ValueError, match=r"not reached: 8 bins on every axis reach E = "):
        adaptive_bake(SHARP, 0.001, min_bins=8, max_bins=8, pairs=1 << 12, search_pairs=1 << 12)


@pytest.mark.parametrize("spec, match", [
    ({"model": "table", "source": ROUGH, "max_error": 0.02, "shape": [8, 8, 8]}, "table.shape: not with 'max_error'"),
    ({"model": "table", "source": ROUGH, "max_error": 0.02, "theta_h": "sqrt"}, "table.theta_h: not with"),
    ({"model": "table", "source": ROUGH, "max_error": 0}, r"table.max_error: 0.0 is outside \(0, 1\)"),
    ({"model": "table", "source": ROUGH, "max_error": 1.5}, "table.max_error: 1.5 is outside"),
    ({"model": "table", "source": ROUGH, "max_error": "tight"}, "table.max_error: expected a number"),
])
def test_spec_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        models.from_spec(spec)


@pytest.mark.parametrize("bad", [0, 1, 1.5, -0.1, float("nan"), True])
def test_adaptive_bake_rejects_targets_outside_the_open_interval(bad):
    with pytest.raises(ValueError, match="max_error"):
        adaptive_bake({"model": "lambert"}, bad)


def test_spec_bakes_an_adaptive_table():
    t = models.from_spec({"model": "table", "source": {"model": "lambert", "albedo": 0.5}, "max_error": 0.01})
    assert t.shape == (8, 8, 8) and t.adaptive.error <= 0.01
    assert t.spec["max_error"] == 0.01 and "shape" not in t.spec


def test_cli_max_error(tmp_path, capsys):
    src = tmp_path / "m.json"
    src.write_text(json.dumps({"id": "rough", "spec": ROUGH}))
    out = str(tmp_path / "out")
    assert main(["bake", str(src), "--out", out, "--max-error", "0.03"]) == 0
    t = tabulate.load(os.path.join(out, "rough.exr"))
    assert t.error["adaptive"]["max_error"] == 0.03 and t.error["value"] <= 0.03
    assert t.shape != MERL_SHAPE
    assert main(["bake", str(src), "--out", out, "--max-error", "0.03"]) == 0  # complete: skipped
    assert "skipped 1" in capsys.readouterr().err
    for args in (["--max-error", "1.5"], ["--max-error", "0"], ["--max-error", "abc"],
                 ["--max-error", "0.01", "--shape", "8,8,8"], ["--max-error", "0.01", "--format", "merl"]):
        assert main(["bake", str(src), "--out", out, *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--max-error" in err, err


def test_recorded_pair_stream_reproduces_the_confirmed_error(rough):
    """The file's record names the confirming pairs: measuring on them gives E again."""
    import re

    m = re.fullmatch(r"SeedSequence\(\[(\d+), (\d+)\]\)\.spawn\(2\)\[1\]", rough.error["adaptive"]["pair_stream"])
    assert m, rough.error["adaptive"]["pair_stream"]
    stream = np.random.SeedSequence([int(m.group(1)), int(m.group(2))]).spawn(2)[1]
    wi, wo = metrics.random_pairs(rough.adaptive.pairs, seed=stream)
    e = metrics.projected_rmse_values(rough.eval(wi, wo), models.from_spec(ROUGH).eval(wi, wo), wi, wo)
    assert e == pytest.approx(rough.adaptive.error, rel=1e-12)

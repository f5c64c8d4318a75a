"""Neural fits: the ONNX graph against independent references, the "neural" model, the
service, the CLI, and short seeded trainings (deterministic, error falling)."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
from fastapi.testclient import TestClient

from brdf import models
from brdf.models.halfdiff import fold_phi_d, to_halfdiff
from brdf.tabulate import metrics
from brdf.tabulate.neural import nbrdf, network, onnx_export
from brdf.tabulate.neural.fit import fit, initial_weights
from network_reference import float32_error_bound, reference_network, transform_error_bound

LAMBERT = {"model": "lambert", "albedo": [0.2, 0.5, 0.8]}
TINY = dict(hidden=(8, 8), epochs=4, samples=16384, batch=1024, progress=False, validation_pairs=1 << 14)


def _pairs(n, seed):
    wi, wo = metrics.random_pairs(n, seed=seed)
    return wi, wo


def _session(model, **kw):
    return ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"], **kw)


def _run(sess, wi, wo, outputs=None):
    return sess.run(outputs, {"wi": np.asarray(wi, np.float32), "wo": np.asarray(wo, np.float32)})


def _special_pairs():
    """Near the normal, retro-reflection, mirror, phi_d on the fold (d_y = 0), grazing."""
    wi = np.array([[0, 0, 1], [0.3, 0.2, 0.9], [0.6, 0, 0.8], [0.6, 0, 0.8], [0.0, 0.9999, 0.01],
                   [1e-4, 0, 1], [0.5, -0.5, 0.7]], float)
    wo = np.array([[0, 0, 1], [0.3, 0.2, 0.9], [-0.6, 0, 0.8], [0.2, 0, 0.98], [0.0, -0.9999, 0.01],
                   [-1e-4, 0, 1], [-0.1, 0.3, 0.9]], float)
    return wi / np.linalg.norm(wi, axis=1, keepdims=True), wo / np.linalg.norm(wo, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def chrome_graph():
    return onnx_export.build_model(nbrdf.load_weights("chrome"), {"source": {"model": "nbrdf"}},
                                   features_output=True)


def test_graph_transform_equals_halfdiff(chrome_graph):
    """The in-graph (trig-free) float32 transform gives the network inputs computed in
    float64 from models.halfdiff angles with phi_d folded, as the paper defines them,
    within the bound of its float32 arithmetic (tests/network_reference.py)."""
    wi, wo = _pairs(50_000, 3)
    swi, swo = _special_pairs()
    wi, wo = np.concatenate([wi, swi]), np.concatenate([wo, swo])
    _, x = _run(_session(chrome_graph), wi, wo)
    th, _, td, pd = to_halfdiff(wi, wo)
    ref = network.net_inputs(th, td, fold_phi_d(pd))
    bound = transform_error_bound(th)
    assert np.all(np.abs(x - ref) <= bound)
    assert np.median(np.abs(x - ref).max(axis=1)) < 1e-6  # float32's accuracy, not the bound's
    # reciprocity: swapping wi and wo gives the same inputs (fold), hence the same f
    _, x2 = _run(_session(chrome_graph), wo[:-7], wi[:-7])
    assert np.all(np.abs(x2 - x[:-7]) <= 2 * bound[:-7])


def test_graph_equals_the_shipped_fit(chrome_graph):
    """A shipped NBRDF network exported to ONNX: its float32 network against the float64
    network at the graph's own inputs, and end to end against NeuralMERL (float64, from the
    directions), each within the bound of float32 arithmetic on every CPU."""
    weights = nbrdf.load_weights("chrome")
    wi, wo = _pairs(50_000, 4)
    f, x = _run(_session(chrome_graph), wi, wo)
    exact = reference_network(weights, x)
    assert np.all(np.abs(f - exact) <= float32_error_bound(weights, x))
    th, _, td, pd = to_halfdiff(wi, wo)
    ref = nbrdf.NeuralMERL("chrome").eval(wi, wo)
    bound = float32_error_bound(weights, network.net_inputs(th, td, fold_phi_d(pd)), transform_error_bound(th))
    assert np.all(np.abs(f - ref) <= bound)
    assert ref.max() > 100  # the specular peak is among the pairs compared


def test_graph_below_horizon_and_invalid_is_zero(chrome_graph):
    sess = _session(chrome_graph)
    wo = np.tile([0.1, 0.2, 0.97], (8, 1))
    wi = np.array([[0, 0, -1], [0.5, 0, 0], [0.3, 0.1, -1e-3], [np.nan, 0, 1], [np.inf, 0, 1],
                   [0, 0, np.inf], [0, 0, 0], [0, 0, 1]], np.float32)
    f, _ = _run(sess, wi, wo)
    assert np.all(np.isfinite(f))
    np.testing.assert_array_equal(f[:7], 0)
    assert np.all(f[7] > 0)
    f2, _ = _run(sess, wo, wi)  # the same with the roles swapped
    np.testing.assert_array_equal(f2[:7], 0)


@pytest.fixture(scope="module")
def lambert_fit():
    return fit(LAMBERT, seed=0, **TINY)


@pytest.fixture(scope="module")
def lambert_file(lambert_fit, tmp_path_factory):
    path = tmp_path_factory.mktemp("neural") / "lambert.onnx"
    lambert_fit.save(path)
    return str(path)


def test_training_is_deterministic_with_a_seed(lambert_fit):
    again = fit(LAMBERT, seed=0, **TINY)
    for a, b in zip(lambert_fit.weights, again.weights):
        np.testing.assert_array_equal(a, b)
    assert again.loss == lambert_fit.loss
    other = fit(LAMBERT, seed=1, **{**TINY, "epochs": 1})
    assert not np.array_equal(other.weights[0], lambert_fit.weights[0])


def test_a_short_fit_beats_the_untrained_net(lambert_fit):
    """Against the closed form albedo / pi, on pairs independent of the training pairs."""
    from brdf.tabulate.neural.fit import NetworkBRDF

    ref = models.from_spec(LAMBERT)
    untrained = NetworkBRDF(initial_weights(TINY["hidden"], 3, seed=0))
    trained = lambert_fit.brdf()
    for metric in (metrics.projected_rmse, metrics.log_error):
        before = metric(untrained, ref, n=1 << 14, seed=9)
        after = metric(trained, ref, n=1 << 14, seed=9)
        assert after < 0.5 * before, (metric.__name__, before, after)
    assert lambert_fit.history[-1] < lambert_fit.history[0]


def test_onnx_file_equals_the_neural_model_and_the_numpy_net(lambert_fit, lambert_file):
    wi, wo = _pairs(20_000, 5)
    direct = ort.InferenceSession(lambert_file, providers=["CPUExecutionProvider"]).run(
        None, {"wi": wi.astype(np.float32), "wo": wo.astype(np.float32)})[0]
    brdf = models.from_spec({"model": "neural", "path": lambert_file, "threads": 2})
    f = brdf.eval(wi, wo)
    assert f.dtype == np.float64 and f.shape == (20_000, 3)
    np.testing.assert_array_equal(f, direct.astype(np.float64))
    # the file's float32 graph against the fit's network (float64), within float32 rounding
    th, _, td, pd = to_halfdiff(wi, wo)
    x = network.net_inputs(th, td, fold_phi_d(pd))
    bound = float32_error_bound(lambert_fit.weights, x, transform_error_bound(th))
    assert np.all(np.abs(f - lambert_fit.brdf().eval(wi, wo)) <= bound)
    # the base-class conventions: invalid and below-horizon input give 0
    bad = np.array([[0, 0, -1], [np.nan, 0, 1], [0, 0, 0]])
    np.testing.assert_array_equal(brdf.eval(bad, [0, 0, 1]), 0)


def test_metadata(lambert_fit, lambert_file):
    meta = onnx_export.read_metadata(lambert_file)
    for key in onnx_export.METADATA_KEYS:
        assert key in meta
    assert meta["format_version"] == onnx_export.FORMAT_VERSION
    assert json.loads(meta["source"]) == LAMBERT
    assert int(meta["channels"]) == 3
    n = sum(w.size for w in lambert_fit.weights)
    assert int(meta["parameters"]) == n == 6 * 8 + 8 + 8 * 8 + 8 + 8 * 3 + 3
    assert float(meta["loss"]) == pytest.approx(lambert_fit.loss, rel=1e-5)
    v = json.loads(meta["validation"])
    assert v["E"] == pytest.approx(lambert_fit.validation["E"]) and v["log_error"] >= 0


def test_a_fit_file_passes_the_upload_check(lambert_fit, lambert_file):
    """What ``brdf fit`` writes is what an upload may be (tests/test_hostile_files.py: what
    it may not be)."""
    from brdf.tabulate.neural import validate

    meta = validate.check_upload(lambert_file, "lambert.onnx")
    assert meta == onnx_export.read_metadata(lambert_file)
    assert meta["hidden"] == ",".join(map(str, TINY["hidden"]))


def test_bad_files_give_a_clear_error(tmp_path, lambert_file):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"this is not onnx")
    with pytest.raises(ValueError, match="junk.onnx"):
        models.from_spec({"model": "neural", "path": str(junk)})
    with pytest.raises(ValueError, match="missing.onnx"):
        models.from_spec({"model": "neural", "path": str(tmp_path / "missing.onnx")})
    import onnx
    from onnx import TensorProto, helper

    g = helper.make_graph([helper.make_node("Identity", ["a"], ["b"])], "g",
                          [helper.make_tensor_value_info("a", TensorProto.FLOAT, [1])],
                          [helper.make_tensor_value_info("b", TensorProto.FLOAT, [1])])
    other = tmp_path / "other.onnx"
    onnx.save(helper.make_model(g), str(other))
    with pytest.raises(ValueError, match="other.onnx.*not a neural BRDF fit"):
        models.from_spec({"model": "neural", "path": str(other)})
    for spec, field in (({"model": "neural"}, "neural.path"),
                        ({"model": "neural", "path": lambert_file, "threads": 0}, "neural.threads"),
                        ({"model": "neural", "path": lambert_file, "x": 1}, "neural.x")):
        with pytest.raises(ValueError, match=field):
            models.from_spec(spec)


def test_sampling_through_the_baked_table(lambert_file):
    brdf = models.from_spec({"model": "neural", "path": lambert_file})
    rng = np.random.default_rng(7)
    wo = np.tile([0.4, 0.1, 0.9], (4000, 1))
    s = brdf.sample(wo, rng.random((4000, 3)))
    ok = s.pdf > 0
    assert ok.mean() > 0.99 and np.all(s.wi[ok, 2] > 0)
    np.testing.assert_allclose(brdf.pdf(s.wi[ok], wo[ok]), s.pdf[ok], rtol=1e-6)
    expect = brdf.eval(s.wi[ok], wo[ok]) * (s.wi[ok, 2] / s.pdf[ok])[:, None]
    np.testing.assert_allclose(s.weight[ok], expect, rtol=1e-9)
    assert brdf.table() is brdf.table()  # baked once


def test_service_serves_the_uploaded_file_as_onnxruntime_does(lambert_file, tmp_path):
    from brdf.service.app import create_app
    from brdf.service.catalog import Catalog
    from brdf.service.deps import get_catalog, get_settings
    from brdf.service.settings import Settings

    settings = Settings(builtin=False, api_token="t", data_dir=str(tmp_path))
    catalog = Catalog([])
    app = create_app(Settings(builtin=False))
    app.dependency_overrides[get_settings] = lambda: settings
    app.dependency_overrides[get_catalog] = lambda: catalog
    app.state.catalog = catalog
    wi, wo = _pairs(64, 6)
    with open(lambert_file, "rb") as f:
        data = f.read()
    with TestClient(app) as client:
        r = client.post("/v1/materials", data={"id": "fit"}, files={"file": ("fit.onnx", data)},
                        headers={"Authorization": "Bearer t"})
        assert r.status_code == 201, r.text
        r = client.post("/v1/materials/fit/eval", json={"wi": wi.tolist(), "wo": wo.tolist()})
        assert r.status_code == 200, r.text
        served = np.array(r.json()["value"])
    direct = ort.InferenceSession(lambert_file, providers=["CPUExecutionProvider"]).run(
        None, {"wi": wi.astype(np.float32), "wo": wo.astype(np.float32)})[0]
    np.testing.assert_allclose(served, direct, rtol=1e-6, atol=1e-9)


def test_cli_fit_and_info(tmp_path, capsys):
    from brdf.service.cli import main

    src = tmp_path / "lam.json"
    src.write_text(json.dumps({"id": "lam", "spec": LAMBERT}))
    out = tmp_path / "lam.onnx"
    code = main(["fit", str(src), "-o", str(out), "--hidden", "4,4", "--epochs", "1", "--samples", "4096"])
    assert code == 0 and out.is_file()
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert '"model": "lambert"' in text and "parameters: 63" in text and "validation:" in text
    assert main(["fit", str(src), "-o", str(tmp_path / "x.onnx"), "--hidden", "0"]) == 2
    assert main(["info", str(tmp_path / "missing.onnx")]) == 2


def test_fit_from_a_table_file_records_its_hash(tmp_path):
    """A table file as SOURCE: the fit reads the table, and the metadata names the file and
    its sha256 (computed here with hashlib)."""
    import hashlib

    from brdf import tabulate

    path = tmp_path / "small.exr"
    tabulate.bake(LAMBERT, shape=(8, 8, 16), error_pairs=0).save(path)
    result = fit(str(path), seed=0, **{**TINY, "epochs": 1})
    assert result.source == {"file": "small.exr", "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    out = tmp_path / "small.onnx"
    result.save(out)
    assert json.loads(onnx_export.read_metadata(out)["source"]) == result.source

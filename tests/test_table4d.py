"""The anisotropic (4D) half-angle table: folds against the models they are applied to,
lookups against slow scalar references written from the documented conventions
(brdf.tabulate.tables.table4d), the bake, the EXR layout, the spec, the command line, and
the 3D bake's refusal of anisotropic sources."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from brdf import models
from brdf.models.base import BRDF
from brdf.tabulate import metrics
from brdf.tabulate.tables import exr, io, table4d
from brdf.tabulate.tables.bake import average_values, bake as bake3, fill_below_horizon
from brdf.tabulate.tables.table4d import AnisotropicTable

GGX_ANISO = {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Cu"}
WARD_ANISO = {"model": "ward", "rho_d": 0.05, "rho_s": 0.4, "alpha_x": 0.05, "alpha_y": 0.25}
AS_ANISO = {"model": "ashikhmin-shirley", "rd": 0.3, "rs": 0.1, "nu": 20.0, "nv": 400.0}
ORTHOTROPIC = [pytest.param(s, id=s["model"]) for s in (GGX_ANISO, WARD_ANISO, AS_ANISO)]


class RotatedGGX(BRDF):
    """Test-only general anisotropic model: anisotropic GGX turned by 30 deg about z (its
    grooves no longer lie along x or y, so it is not mirror-symmetric in x or y)."""

    isotropic = False

    def __init__(self, degrees=30.0):
        self.inner = models.from_spec(GGX_ANISO)
        self.channels = self.inner.channels
        a = math.radians(degrees)
        self.rot = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0, 0, 1]])
        self.spec = {"model": "test-rotated-ggx", "degrees": degrees}

    def _eval(self, wi, wo):
        return self.inner.eval(wi @ self.rot.T, wo @ self.rot.T)


# -- an independent statement of the conventions ----------------------------------------------
def _rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def _ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def _dirs(th, ph, td, pd):
    """wi = R_z(phi_h) R_y(theta_h) d, wo = wi mirrored about h (explicit matrices)."""
    d = np.array([math.sin(td) * math.cos(pd), math.sin(td) * math.sin(pd), math.cos(td)])
    wi = _rz(ph) @ (_ry(th) @ d)
    h = _rz(ph) @ np.array([math.sin(th), 0.0, math.cos(th)])
    return wi, 2 * (wi @ h) * h - wi


def _angles(wi, wo):
    h = (wi + wo) / np.linalg.norm(wi + wo)
    th = math.atan2(math.hypot(h[0], h[1]), h[2])
    ph = math.atan2(h[1], h[0])
    d = _ry(-th) @ (_rz(-ph) @ wi)
    return th, ph, math.atan2(math.hypot(d[0], d[1]), d[2]), math.atan2(d[1], d[0])


def _fold(ph, pd, symmetry):
    """The documented fold: phi_h mod 2 pi; orthotropic: -pi if >= pi, then (pi - phi_h,
    -phi_d) if > pi/2; phi_d mod pi."""
    ph = ph % (2 * math.pi)
    if symmetry == "orthotropic":
        if ph >= math.pi:
            ph -= math.pi
        if ph > math.pi / 2:
            ph, pd = math.pi - ph, -pd
    return ph, pd % math.pi


def _period(symmetry):
    return 2 * math.pi if symmetry == "general" else math.pi / 2


def _theta_h_coord(th, nh, mapping):
    return (math.sqrt(th / (math.pi / 2)) if mapping == "sqrt" else th / (math.pi / 2)) * nh


def _centre(i, g, j, k, shape, mapping, symmetry):
    nh, nph, nd, npd = shape
    u = (i + 0.5) / nh
    th = (u * u if mapping == "sqrt" else u) * math.pi / 2
    return th, (g + 0.5) / nph * _period(symmetry), (j + 0.5) / nd * math.pi / 2, (k + 0.5) / npd * math.pi


def _stored_bin(i, g, j, k, shape, mapping, symmetry):
    """The bin that holds the lattice point (i, g, j, k) (g, k possibly outside the grid):
    its centre's angles folded, then located."""
    nh, nph, nd, npd = shape
    th, ph, td, pd = _centre(i, g, j, k, shape, mapping, symmetry)
    ph, pd = _fold(ph, pd, symmetry)
    return i, int(round(ph / _period(symmetry) * nph - 0.5)) % nph, j, int(round(pd / math.pi * npd - 0.5)) % npd


def _weight(table, b):
    """Per channel: cos theta_i cos theta_o of the centre, 2^-60 below the horizon, 0 where
    the channel is not measured."""
    th, ph, td, pd = _centre(*b, table.shape, table.theta_h, table.symmetry)
    wi, wo = _dirs(th, ph, td, pd)
    c = wi[2] * wo[2] if wi[2] > 0 and wo[2] > 0 else 2.0 ** -60
    return np.where(table.values[b] < 0, 0.0, c)


def reference_linear(table, wi, wo):
    """The 16-neighbour weighted multilinear lookup, slowly, one query."""
    nh, nph, nd, npd = table.shape
    th, ph, td, pd = _angles(wi, wo)
    ph, pd = _fold(ph, pd, table.symmetry)
    coords = [_theta_h_coord(th, nh, table.theta_h) - 0.5, ph / _period(table.symmetry) * nph - 0.5,
              td / (math.pi / 2) * nd - 0.5, pd / math.pi * npd - 0.5]
    corners = []
    for axis, (u, n) in enumerate(zip(coords, table.shape)):
        if axis in (0, 2):  # clamped
            u = min(max(u, 0.0), n - 1.0)
            lo = min(int(math.floor(u)), max(n - 2, 0))
            corners.append(((lo, 1 - (u - lo)), (min(lo + 1, n - 1), u - lo)))
        else:  # lattice extended beyond the grid; the fold says which bin holds a point
            lo = math.floor(u)
            corners.append(((lo, 1 - (u - lo)), (lo + 1, u - lo)))
    num, den = np.zeros(table.channels), np.zeros(table.channels)
    for a in corners[0]:
        for b in corners[1]:
            for c in corners[2]:
                for d in corners[3]:
                    w = a[1] * b[1] * c[1] * d[1]
                    if w == 0:
                        continue
                    bin_ = _stored_bin(a[0], b[0], c[0], d[0], table.shape, table.theta_h, table.symmetry)
                    cw = _weight(table, bin_)
                    num += w * cw * table.values[bin_]
                    den += w * cw
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)


def reference_nearest(table, wi, wo):
    nh, nph, nd, npd = table.shape
    th, ph, td, pd = _angles(wi, wo)
    ph, pd = _fold(ph, pd, table.symmetry)
    idx = (int(_theta_h_coord(th, nh, table.theta_h)), int(ph / _period(table.symmetry) * nph),
           int(td / (math.pi / 2) * nd), int(pd / math.pi * npd))
    idx = tuple(min(max(x, 0), n - 1) for x, n in zip(idx, table.shape))
    return np.maximum(table.values[idx], 0.0)


def _hemi(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-9
    return v / np.linalg.norm(v, axis=1)[:, None]


# -- folds against the models ----------------------------------------------------------------
def _random_angles(rng, n):
    return (rng.uniform(0, math.pi / 2, n), rng.uniform(-math.pi, math.pi, n),
            rng.uniform(0, math.pi / 2, n), rng.uniform(-math.pi, math.pi, n))


def _fold_change(brdf, symmetry, seed=0, n=4000):
    """max relative change of f between random angles and their folded images (pairs with
    both directions above the horizon)."""
    rng = np.random.default_rng(seed)
    a, b = [], []
    for th, ph, td, pd in zip(*_random_angles(rng, n)):
        wi, wo = _dirs(th, ph, td, pd)
        if wi[2] <= 0.02 or wo[2] <= 0.02:
            continue
        fph, fpd = _fold(ph, pd, symmetry)
        a.append((wi, wo))
        b.append(_dirs(th, fph, td, fpd))
    f = brdf.eval(np.array([x[0] for x in a]), np.array([x[1] for x in a]))
    g = brdf.eval(np.array([x[0] for x in b]), np.array([x[1] for x in b]))
    return float(np.max(np.abs(f - g) / np.maximum(np.maximum(f, g), 1e-300)))


@pytest.mark.parametrize("spec", ORTHOTROPIC)
def test_orthotropic_fold_holds_for_the_models_it_is_applied_to(spec):
    assert _fold_change(models.from_spec(spec), "orthotropic") < 1e-9


def test_general_fold_holds_and_orthotropic_fails_for_a_rotated_ggx():
    rotated = RotatedGGX()
    assert _fold_change(rotated, "general") < 1e-9
    assert _fold_change(rotated, "orthotropic") > 0.1


def test_asymmetry_measure_and_refusal():
    for spec in (GGX_ANISO, WARD_ANISO, AS_ANISO):
        assert max(table4d.asymmetry(models.from_spec(spec), "orthotropic").values()) < 1e-12
    found = table4d.asymmetry(RotatedGGX(), "orthotropic")
    assert found["reciprocity"] < 1e-12 and min(found["mirror x"], found["mirror y"]) > 10 * table4d.MAX_ASYMMETRY
    with pytest.raises(ValueError, match=r"table.symmetry: .*not orthotropic \(mirror x.*\"general\""):
        table4d.bake(RotatedGGX(), shape=(4, 4, 4, 4), symmetry="orthotropic", error_pairs=0)
    table4d.bake(RotatedGGX(), shape=(4, 4, 4, 4), symmetry="general", error_pairs=0)


# -- lookups against the references -----------------------------------------------------------
def _random_table(shape, symmetry, mapping, seed, missing=0.0, channels=3):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.1, 2.0, shape + (channels,))
    if missing:
        v[rng.random(shape) < missing] = -1.0
    return AnisotropicTable(v, theta_h=mapping, symmetry=symmetry)


LOOKUP_CASES = [
    pytest.param((6, 5, 7, 8), "orthotropic", "sqrt", 0.0, id="ortho-sqrt"),
    pytest.param((5, 7, 6, 9), "general", "linear", 0.0, id="general-linear"),
    pytest.param((6, 1, 5, 6), "orthotropic", "linear", 0.0, id="ortho-one-phi_h-bin"),
    pytest.param((6, 4, 7, 8), "orthotropic", "sqrt", 0.2, id="ortho-not-measured"),
    pytest.param((5, 6, 6, 7), "general", "sqrt", 0.2, id="general-not-measured"),
]


@pytest.mark.parametrize("shape, symmetry, mapping, missing", LOOKUP_CASES)
def test_linear_lookup_matches_reference(shape, symmetry, mapping, missing):
    table = _random_table(shape, symmetry, mapping, seed=1, missing=missing)
    rng = np.random.default_rng(2)
    wi, wo = _hemi(rng, 400), _hemi(rng, 400)
    got = table.eval(wi, wo)
    want = np.array([reference_linear(table, a, b) for a, b in zip(wi, wo)])
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6)


@pytest.mark.parametrize("shape, symmetry, mapping, missing", LOOKUP_CASES)
def test_nearest_lookup_matches_reference(shape, symmetry, mapping, missing):
    table = _random_table(shape, symmetry, mapping, seed=3, missing=missing).with_interpolation("nearest")
    rng = np.random.default_rng(4)
    wi, wo = _hemi(rng, 400), _hemi(rng, 400)
    want = np.array([reference_nearest(table, a, b) for a, b in zip(wi, wo)])
    np.testing.assert_allclose(table.eval(wi, wo), want, rtol=1e-12)


def test_per_channel_weights_and_the_brdf_contract():
    v = np.random.default_rng(5).uniform(0.1, 1.0, (5, 4, 5, 6, 3))
    v[1, 2, 3, 4, 0] = -1.0  # channel 0 not measured in one bin: a weight per channel
    table = AnisotropicTable(v, symmetry="general")
    assert table.interpolation_values().shape[-1] == 6
    rng = np.random.default_rng(6)
    wi, wo = _hemi(rng, 200), _hemi(rng, 200)
    want = np.array([reference_linear(table, a, b) for a, b in zip(wi, wo)])
    np.testing.assert_allclose(table.eval(wi, wo), want, rtol=2e-5, atol=1e-6)
    bad = np.array([[0, 0, -1.0], [np.nan, 0, 1], [0, 0, 0]])
    assert np.all(table.eval(bad, np.array([[0, 0, 1.0]])) == 0)
    assert table.eval(wi[:1], wo).shape == (200, 3)  # a one-row side broadcasts
    s = table.sample(wo, rng.random((200, 3)))  # the table's own sampler
    ok = s.pdf > 0  # a half vector may reflect wo below the horizon: a failed sample
    assert ok.mean() > 0.9 and np.all(s.weight[~ok] == 0)
    np.testing.assert_allclose(table.pdf(s.wi[ok], wo[ok]), s.pdf[ok], rtol=1e-8)
    np.testing.assert_allclose(s.weight[ok], table.eval(s.wi[ok], wo[ok]) * (s.wi[ok, 2] / s.pdf[ok])[:, None],
                               rtol=1e-9)


def test_bins_hold_centre_values_filled_below_horizon_per_slab():
    src = models.from_spec(WARD_ANISO)
    shape = (6, 3, 8, 6)
    table = table4d.bake(src, shape=shape, error_pairs=0)
    th, ph, td, pd = table4d.bin_centres4(shape, "sqrt", "orthotropic")
    for g in range(shape[1]):
        raw = np.empty((shape[0], shape[2], shape[3], 3))
        for i in range(shape[0]):
            for j in range(shape[2]):
                for k in range(shape[3]):
                    wi, wo = _dirs(th[i], ph[g], td[j], pd[k])
                    raw[i, j, k] = src.eval(wi, wo)[0] if wi[2] > 0 and wo[2] > 0 else 0.0
        np.testing.assert_allclose(table.values[:, g], fill_below_horizon(raw, "sqrt"), rtol=1e-9)


# -- error, shape, and isotropic sources --------------------------------------------------------
def test_default_shape_is_within_one_percent_for_anisotropic_ggx():
    """E at the default shape (0.49 % on 2^20 pairs in docs/anisotropic-tables.md); 2^16 pairs
    here: across 8 seeds the estimate spread by 0.03 % (std), so 1 % is far outside it."""
    assert np.prod(table4d.DEFAULT_SHAPE) * 12 <= 64 << 20
    src = models.from_spec(GGX_ANISO)
    table = table4d.bake(src, error_pairs=0)
    assert metrics.projected_rmse(table, src, n=1 << 16, seed=11) < 0.01


def test_isotropic_source_in_4d_equals_its_3d_table():
    spec = {"model": "microfacet", "alpha": 0.25, "ior": "Au"}
    src = models.from_spec(spec)
    t3 = bake3(src, shape=(24, 24, 48), error_pairs=0)
    t4 = table4d.bake(src, shape=(24, 4, 24, 48), symmetry="general", error_pairs=0)
    assert t4.isotropic and not table4d.bake(GGX_ANISO, shape=(4, 2, 4, 4), error_pairs=0).isotropic
    e3 = metrics.projected_rmse(t3, src, n=1 << 16, seed=1)
    e4 = metrics.projected_rmse(t4, src, n=1 << 16, seed=1)
    between = metrics.projected_rmse(t4, t3, n=1 << 16, seed=1)
    assert between < 1e-3 * e3  # the same bins and the same blend (to float32 rounding)
    assert abs(e4 - e3) < 1e-3 * e3


# -- the 3D bake ----------------------------------------------------------------------------------
def test_3d_bake_refuses_anisotropic_sources_unless_averaged():
    with pytest.raises(ValueError, match="table.average_phi_h: the source is anisotropic.*4D"):
        models.from_spec({"model": "table", "shape": [8, 8, 16], "source": WARD_ANISO})
    with pytest.raises(ValueError, match="average_phi_h"):
        bake3(models.from_spec(GGX_ANISO), shape=(8, 8, 16))
    t = models.from_spec({"model": "table", "shape": [16, 16, 32], "source": GGX_ANISO, "average_phi_h": True})
    assert t.error["average_phi_h"] == {"rule": "midpoint", "nodes": 32}
    src = models.from_spec(GGX_ANISO)
    assert t.error["value"] == pytest.approx(metrics.projected_rmse(t, src, n=t.error["pairs"], seed=0))
    with pytest.raises(ValueError, match="average_phi_h: expected true or false"):
        models.from_spec({"model": "table", "shape": [8, 8, 8], "source": GGX_ANISO, "average_phi_h": 1})


def test_phi_h_average_quadrature_converges():
    src = models.from_spec(GGX_ANISO)
    a = average_values(src, (12, 12, 24), "sqrt", nodes=32)
    b = average_values(src, (12, 12, 24), "sqrt", nodes=256)
    # the exact phi_h average of one bin, by the test's own rule
    th, td, pd = (0.5 / 12) ** 2 * math.pi / 2, 0.5 / 12 * math.pi / 2, 0.5 / 24 * math.pi
    phis = (np.arange(4096) + 0.5) * 2 * math.pi / 4096
    pairs = [_dirs(th, p, td, pd) for p in phis]
    exact = src.eval(np.array([x[0] for x in pairs]), np.array([x[1] for x in pairs])).mean(axis=0)
    np.testing.assert_allclose(b[0], exact, rtol=1e-6)
    assert np.sqrt(np.mean((a - b) ** 2) / np.mean(b ** 2)) < 1e-3


# -- files ------------------------------------------------------------------------------------------
def test_exr_round_trip_exact(tmp_path):
    src = models.from_spec(WARD_ANISO)
    table = table4d.bake(src, shape=(6, 3, 5, 8), error_pairs=1 << 12)
    path = tmp_path / "w.exr"
    io.save(table, path)
    back = io.load(path)
    assert isinstance(back, AnisotropicTable)
    assert back.shape == table.shape and back.symmetry == "orthotropic" and back.isotropic is False
    np.testing.assert_array_equal(back.values, table.values.astype(np.float32))
    assert back.error == json.loads(json.dumps(table.error)) and back.source == table.source
    again = tmp_path / "again.exr"
    io.save(back, again)
    np.testing.assert_array_equal(io.load(again).values, back.values)  # float32 values: exact
    three = tmp_path / "three.exr"
    io.save(bake3({"model": "lambert", "albedo": 0.5}, shape=(4, 4, 8), error_pairs=0), three)
    assert io.load(three).shape == (4, 4, 8)  # the same loader opens both
    spec_table = models.from_spec({"model": "table", "path": str(path), "interpolation": "nearest"})
    assert isinstance(spec_table, AnisotropicTable) and spec_table.interpolation == "nearest"


def _write_header(path, **override):
    import OpenEXR

    nh, nph, nd, npd = 2, 3, 2, 4
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "brdfFormat": exr.FORMAT_4D, "brdfShape": json.dumps([nh, nph, nd, npd]), "brdfAxes": exr.AXES_4D,
              "brdfSymmetry": "general", "brdfIsotropic": 0, "brdfThetaHalf": "sqrt", "brdfChannels": "Y",
              "units": "1/sr", "brdfSource": "{}"}
    header.update(override)
    OpenEXR.File(header, {"Y": np.ones((nh * nph * nd, npd), np.float32)}).write(str(path))


@pytest.mark.parametrize("override, message", [
    ({"brdfShape": json.dumps([2, 3, 2])}, "brdfShape: expected four positive integers"),
    ({"brdfShape": "[2, 3,"}, "bad 4D table header"),
    ({"brdfShape": json.dumps([1 << 20, 1 << 20, 1 << 10, 1 << 10])}, "at most"),
    ({"brdfShape": json.dumps([2, 3, 3, 4])}, "image is 4 x 12, but brdfShape"),
    ({"brdfSymmetry": "radial"}, "brdfSymmetry: 'radial' is not one of"),
    ({"brdfAxes": "theta_h,theta_d,phi_h,phi_d"}, "brdfAxes"),
    ({"brdfIsotropic": 2}, "brdfIsotropic"),
    ({"brdfThetaHalf": "cubic"}, "brdfThetaHalf"),
    ({"brdfChannels": "R"}, "does not match the image channels"),
])
def test_malformed_4d_headers_are_refused_before_decoding(tmp_path, override, message):
    path = tmp_path / "bad.exr"
    _write_header(path, **override)
    with pytest.raises(exr.ExrFormatError, match=message) as info:
        exr.read(path, name="bad.exr")
    assert "bad.exr" in str(info.value)


def test_well_formed_4d_header_reads(tmp_path):
    path = tmp_path / "ok.exr"
    _write_header(path)
    t = exr.read(path)
    assert t.shape == (2, 3, 2, 4) and np.all(t.values == 1.0)


# -- the command line -----------------------------------------------------------------------------
def test_cli_bakes_4d_and_refuses_anisotropic_3d(tmp_path, capsys):
    from brdf.service.cli import main

    materials = tmp_path / "m.json"
    materials.write_text(json.dumps({"id": "brushed", "spec": WARD_ANISO}))
    out = str(tmp_path / "out")
    assert main(["bake", str(materials), "--out", out, "--shape", "8,8,16"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "anisotropic" in err[0] and "--shape NH,NPH,ND,NP" in err[0]
    assert main(["bake", str(materials), "--out", out, "--shape", "8,4,8,8"]) == 0
    t = io.load(f"{out}/brushed.exr")
    assert t.shape == (8, 4, 8, 8) and t.symmetry == "orthotropic"
    assert main(["bake", str(materials), "--out", out, "--shape", "8,4,8,8", "--symmetry", "general"]) == 0
    assert io.load(f"{out}/brushed.exr").symmetry == "general"  # another symmetry is not complete
    capsys.readouterr()
    assert main(["info", f"{out}/brushed.exr"]) == 0
    assert "shape: 8 x 4 x 8 x 8 (theta_h sqrt, phi_h (general), theta_d, phi_d)" in capsys.readouterr().out
    assert main(["bake", str(materials), "--out", out, "--shape", "8,8,8", "--symmetry", "general"]) == 2
    assert main(["bake", str(materials), "--out", out, "--shape", "8,4,8,8,1"]) == 2


# -- sampling ------------------------------------------------------------------------------
@pytest.mark.parametrize("symmetry", ["orthotropic", "general"])
@pytest.mark.parametrize("theta, phi", [(30.0, 20.0), (70.0, 135.0)])
def test_a_4d_table_samples_itself(symmetry, theta, phi):
    """The table's sample and pdf are its own view-node sampler's (chi-square against its
    pdf), with pdf(sample) == sample pdf, weight = f cos / pdf, and efficiency near 1."""
    from chi2 import chi2_test, sidak

    table = models.from_spec({"model": "table", "source": GGX_ANISO, "shape": [32, 8, 16, 24],
                              "symmetry": symmetry})
    t, p = math.radians(theta), math.radians(phi)
    wo = np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])
    r = chi2_test(table, wo, 100_000, seed=int(theta + phi), order=7, max_sub=256)
    assert r.passed(sidak(0.01, 4)), r.report(sidak(0.01, 4))
    rng = np.random.default_rng(3)
    s = table.sample(np.broadcast_to(wo, (20000, 3)), rng.random((20000, 3)))
    ok = s.pdf > 0
    assert ok.mean() > 0.99
    np.testing.assert_allclose(table.pdf(s.wi[ok], wo), s.pdf[ok], rtol=1e-8)
    f = table.eval(s.wi[ok], wo)
    np.testing.assert_allclose(s.weight[ok], f * (s.wi[ok, 2] / s.pdf[ok])[:, None], rtol=1e-9)
    y = s.weight[ok, 1]
    assert np.mean(y) ** 2 / np.mean(y * y) > 0.9  # measured 0.97-0.99 at this shape
    assert table.with_interpolation("nearest").sampling().brdf is not table  # a view guides itself

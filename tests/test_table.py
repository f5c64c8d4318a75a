"""HalfAngleTable: bake at bin centres, lookups against slow scalar references written
from the documented conventions, the BRDF contract, and the "table" spec."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brdf import models
from brdf import tabulate
from brdf.models.base import BRDF
from brdf.tabulate.tables.table import HalfAngleTable


def _hemi(rng, n):
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 1e-9
    return v / np.linalg.norm(v, axis=1)[:, None]


def _angles(wi, wo):
    """Scalar (theta_h, theta_d, phi_d) by explicit rotation matrices (independent path)."""
    h = (wi + wo) / np.linalg.norm(wi + wo)
    th = math.atan2(math.hypot(h[0], h[1]), h[2])
    ph = math.atan2(h[1], h[0])
    rz = np.array([[math.cos(-ph), -math.sin(-ph), 0], [math.sin(-ph), math.cos(-ph), 0], [0, 0, 1]])
    ry = np.array([[math.cos(-th), 0, math.sin(-th)], [0, 1, 0], [-math.sin(-th), 0, math.cos(-th)]])
    d = ry @ (rz @ wi)
    return th, math.atan2(math.hypot(d[0], d[1]), d[2]), math.atan2(d[1], d[0])


def _centre_dirs(th, td, pd):
    """wi, wo of a bin centre with phi_h = 0."""
    d = np.array([math.sin(td) * math.cos(pd), math.sin(td) * math.sin(pd), math.cos(td)])
    ry = np.array([[math.cos(th), 0, math.sin(th)], [0, 1, 0], [-math.sin(th), 0, math.cos(th)]])
    wi = ry @ d
    h = np.array([math.sin(th), 0, math.cos(th)])
    return wi, 2 * (wi @ h) * h - wi


def _below(th, td, pd):
    wi, wo = _centre_dirs(th, td, pd)
    return wi[2] <= 0 or wo[2] <= 0


def ref_linear(values, mapping, wi, wo, weighting="cos"):
    """Slow multilinear reference: bin centres at (i + 1/2)/n, periodic phi_d, clamped
    theta, each neighbour weighted by its centre's cos theta_i cos theta_o ("cos"),
    invalid (negative or below-horizon) neighbours dropped and weights renormalised; where
    no neighbour is valid, the plain multilinear blend of the measured ones below the
    horizon (the documented fallback)."""
    nh, nd, npd, nc = values.shape
    th, td, pd = _angles(wi, wo)
    if pd < 0:
        pd += math.pi
    uh = (math.sqrt(th / (math.pi / 2)) if mapping == "sqrt" else th / (math.pi / 2)) * nh - 0.5
    ud = td / (math.pi / 2) * nd - 0.5
    up = pd / math.pi * npd - 0.5

    def axis(u, n, periodic):
        if periodic:
            i0 = math.floor(u)
            t = u - i0
            return [(i0 % n, 1 - t), ((i0 + 1) % n, t)]
        u = min(max(u, 0.0), n - 1.0)
        i0 = min(int(u), max(n - 2, 0))
        t = u - i0
        return [(i0, 1 - t), (min(i0 + 1, n - 1), t)]

    def centre(i, j, k):
        x = (i + 0.5) / nh
        return (x * x if mapping == "sqrt" else x) * math.pi / 2, (j + 0.5) / nd * math.pi / 2, (k + 0.5) / npd * math.pi

    out = np.zeros(nc)
    for c in range(nc):
        acc = wsum = below_acc = below_sum = 0.0
        for i, a in axis(uh, nh, False):
            for j, b in axis(ud, nd, False):
                for k, g in axis(up, npd, True):
                    ci, co = _centre_dirs(*centre(i, j, k))
                    w = a * b * g * (ci[2] * co[2] if weighting == "cos" else 1.0)
                    v = values[i, j, k, c]
                    if v < 0:
                        continue
                    if not _below(*centre(i, j, k)):
                        if w > 0:
                            acc += w * v
                            wsum += w
                    elif a * b * g > 0:
                        below_acc += a * b * g * v
                        below_sum += a * b * g
        if wsum > 0:
            out[c] = acc / wsum
        else:
            out[c] = below_acc / below_sum if below_sum > 0 else 0.0
    return out


def ref_nearest(values, mapping, wi, wo):
    nh, nd, npd, _ = values.shape
    th, td, pd = _angles(wi, wo)
    if pd < 0:
        pd += math.pi
    x = math.sqrt(th / (math.pi / 2) * nh * nh) if mapping == "sqrt" else th / (math.pi / 2) * nh
    i = min(max(int(x), 0), nh - 1)
    j = min(max(int(td / (math.pi / 2) * nd), 0), nd - 1)
    k = min(max(int(pd / math.pi * npd), 0), npd - 1)
    return np.maximum(values[i, j, k], 0.0)


@pytest.mark.parametrize("mapping,weighting", [("sqrt", "cos"), ("linear", "cos"), ("sqrt", "none")])
@pytest.mark.parametrize("channels,per_channel", [(2, True), (3, True), (3, False), (2, False), (1, False)])
def test_lookups_match_scalar_references(mapping, weighting, channels, per_channel):
    """Bins not measured in some channels only (one weight per channel in the packed
    lookup array) or in all alike (one shared weight)."""
    rng = np.random.default_rng(11)
    values = rng.random((7, 6, 10, channels))
    missing = rng.random(values.shape if per_channel else values.shape[:3] + (1,)) < 0.15
    values[np.broadcast_to(missing, values.shape)] = -1.0  # not measured
    values[3, :, :, :] = -1.0
    table = HalfAngleTable(values, theta_h=mapping, weighting=weighting)
    width = table.interpolation_values().shape[3]
    assert width == (2 * channels if per_channel else channels + 1)
    wi, wo = _hemi(rng, 400), _hemi(rng, 400)
    # include exact bin-centre and near-specular queries
    wo[:50] = wi[:50] * [-1, -1, 1]
    got = table.eval(wi, wo)
    ref = np.array([ref_linear(values, mapping, a, b, weighting) for a, b in zip(wi, wo)])
    # the linear lookup reads float32 copies of c f and c: agreement to float32 precision
    assert np.allclose(got, ref, rtol=1e-6, atol=1e-12)
    table.interpolation = "nearest"
    got = table.eval(wi, wo)
    ref = np.array([ref_nearest(values, mapping, a, b) for a, b in zip(wi, wo)])
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("n", [0, 1, 7, 255, 256, 257, 600])
def test_linear_lookup_across_blocks_of_queries(n):
    """The linear lookup runs over blocks of queries (a vectorised coordinate pass, then
    gathers with prefetches some queries ahead): batches shorter than the prefetch
    distance, ending exactly on, just after and between block boundaries, with raw
    (scaled, tiny, huge) directions and invalid rows among them, all match the scalar
    reference row by row."""
    rng = np.random.default_rng(n + 5)
    values = rng.random((7, 6, 10, 3))
    values[rng.random(values.shape[:3]) < 0.1] = -1.0
    table = HalfAngleTable(values)
    wi, wo = _hemi(rng, n), _hemi(rng, n)
    scale = 10.0 ** rng.integers(-200, 200, size=(n, 1))
    raw_wi = wi * scale
    raw_wo = wo.copy()
    bad = rng.random(n) < 0.1
    raw_wo[bad] = rng.choice([np.nan, np.inf, 0.0], size=(bad.sum(), 1))
    below = rng.random(n) < 0.1
    raw_wo[below, 2] *= -1
    got = table.eval(raw_wi, raw_wo)
    assert got.shape == (n, 3)
    valid = ~bad & ~below
    ref = np.array([ref_linear(values, "sqrt", a, b) if ok else np.zeros(3)
                    for a, b, ok in zip(wi, wo, valid)]).reshape(n, 3)
    assert np.allclose(got, ref, rtol=1e-6, atol=1e-12)


def test_prefetch_compiles_to_a_prefetch_and_reads_nothing():
    """tabulate.prefetch: a 4-d array's element address becomes an x86 prefetch (or the
    target's own), the array is untouched, any index (even one past the end: a prefetch
    cannot fault), and anything but a 4-d array is a typing error."""
    import platform
    import re

    import numba
    from numba import njit

    from brdf.tabulate.tables.prefetch import prefetch

    @njit(cache=False)
    def touch(a, n):
        for i in range(n):
            prefetch(a, i, 1, 2)
        return a.sum()

    a = np.arange(4 * 3 * 5 * 2, dtype=np.float32).reshape(4, 3, 5, 2)
    before = a.copy()
    assert touch(a, 6) == before.sum()
    assert np.array_equal(a, before)
    if platform.machine() in ("x86_64", "AMD64"):
        asm = touch.inspect_asm(touch.signatures[0])
        assert re.search(r"prefetcht0", asm)

    @njit(cache=False)
    def flat(a):
        prefetch(a, 0, 0, 0)

    with pytest.raises(numba.TypingError):
        flat(np.zeros(3))


def test_linear_returns_bin_values_at_centres():
    rng = np.random.default_rng(5)
    values = rng.random((9, 8, 12, 3))
    table = HalfAngleTable(values)
    for _ in range(100):
        i, j, k = rng.integers(9), rng.integers(8), rng.integers(12)
        th, td, pd = ((i + 0.5) / 9) ** 2 * math.pi / 2, (j + 0.5) / 8 * math.pi / 2, (k + 0.5) / 12 * math.pi
        if _below(th, td, pd):
            continue
        wi, wo = _centre_dirs(th, td, pd)
        assert np.allclose(table.eval(wi, wo)[0], values[i, j, k], rtol=1e-6)


@pytest.mark.parametrize("spec", [
    {"model": "lambert", "albedo": [0.2, 0.5, 0.9]},
    {"model": "nbrdf", "material": "gold-metallic-paint"},
    {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "eta": [0.27, 0.68, 1.22], "k": [3.6, 2.6, 2.3]},
])
def test_baked_values_equal_the_source_at_bin_centres(spec):
    try:
        brdf = models.from_spec(spec)
    except ValueError as e:
        pytest.skip(f"model not available: {e}")
    shape = (12, 10, 16)
    table = tabulate.bake(spec, shape=shape, error_pairs=0)
    rng = np.random.default_rng(4)
    below = above = 0

    def centre(i, j, k):
        return ((i + 0.5) / 12) ** 2 * math.pi / 2, (j + 0.5) / 10 * math.pi / 2, (k + 0.5) / 16 * math.pi

    for _ in range(300):
        i, j, k = rng.integers(12), rng.integers(10), rng.integers(16)
        th, td, pd = centre(i, j, k)
        if _below(th, td, pd):
            # the source has no value there: the bin holds that of the nearest bin above
            # the horizon with the same theta_h and phi_d and a smaller theta_d
            lower = [jj for jj in range(j) if not _below(*centre(i, jj, k))]
            if lower:
                assert np.array_equal(table.values[i, j, k], table.values[i, lower[-1], k])
                below += 1
            continue
        wi, wo = _centre_dirs(th, td, pd)
        # float64 on both sides (the NBRDF net too): they differ only by the centre's angles
        # going through directions and back (~1e-15 rad) times the source's relative
        # gradient (< 1e3 here), whatever the CPU or the batch
        assert np.allclose(table.values[i, j, k], brdf.eval(wi, wo)[0], rtol=1e-9, atol=1e-300)
        above += 1
    assert below > 0 and above > 100
    assert np.all(table.values >= 0)


def test_brdf_contract():
    table = tabulate.bake({"model": "nbrdf", "material": "red-fabric"}, shape=(16, 16, 32), error_pairs=0)
    assert isinstance(table, BRDF) and table.channels == 3
    rng = np.random.default_rng(9)
    wi = rng.normal(size=(500, 3))
    wo = rng.normal(size=(500, 3)) * 3.0  # unnormalised, some below the horizon
    wi[:5] = [np.nan, 0, 1]
    wi[5:10] = 0.0
    wo[10:15] = [np.inf, 0, 1]
    wi[15:20] = [1e300, 0, 1e300]
    with np.errstate(all="raise"):
        fast = table.eval(wi, wo)
        slow = BRDF.eval(table, wi, wo)  # the base class's validation around _eval
    assert np.allclose(fast, slow, rtol=1e-12, atol=0)
    assert np.all(np.isfinite(fast)) and np.all(fast >= 0)
    assert np.all(fast[:15] == 0)
    below = (wi[:, 2] <= 0) | (wo[:, 2] <= 0)
    assert np.all(fast[below] == 0)
    # reciprocity
    a, b = _hemi(rng, 300), _hemi(rng, 300)
    assert np.allclose(table.eval(a, b), table.eval(b, a), rtol=1e-9)
    with pytest.raises(ValueError):
        table.eval(np.ones((3, 3)), np.ones((4, 3)))
    s = table.sample(np.array([[0.0, 0.0, 1.0]] * 64), rng.random((64, 3)))
    assert np.all(s.pdf > 0) and np.all(np.isfinite(s.weight))


def test_broadcast_single_direction():
    table = tabulate.bake({"model": "nbrdf", "material": "blue-acrylic"}, shape=(16, 16, 32), error_pairs=0)
    rng = np.random.default_rng(2)
    w1 = np.array([0.1, 0.2, 0.9])
    wo = _hemi(rng, 7)
    assert np.array_equal(table.eval(w1, wo), table.eval(np.tile(w1, (7, 1)), wo))
    assert np.array_equal(table.eval(wo, w1), table.eval(wo, np.tile(w1, (7, 1))))


@pytest.mark.parametrize("mapping", ["sqrt", "linear"])
@pytest.mark.parametrize("shape", [(8, 8, 16), (16, 16, 32), (5, 3, 4)])
def test_lambert_table_is_exact_up_to_the_horizon(mapping, shape):
    """Every pair above the horizon, grazing ones whose neighbouring bin centres all lie
    below it included, gets the constant: exactly from the nearest bin, to float32
    rounding from the linear lookup (its packed array is float32)."""
    table = tabulate.bake({"model": "lambert", "albedo": 0.5}, shape=shape, theta_h=mapping,
                          error_pairs=0)
    rng = np.random.default_rng(3)
    wi, wo = _hemi(rng, 20000), _hemi(rng, 20000)
    wi[:5000, 2] = rng.random(5000) * 1e-3  # grazing
    wi[:5000] /= np.linalg.norm(wi[:5000], axis=1)[:, None]
    assert np.allclose(table.eval(wi, wo), 0.5 / np.pi, rtol=2.0 ** -23, atol=0)
    table.interpolation = "nearest"
    assert np.all(table.eval(wi, wo) == 0.5 / np.pi)


@pytest.mark.parametrize("lookup", ["nearest", "linear"])
def test_a_positive_model_is_positive_in_its_table_up_to_the_horizon(lookup):
    """No pair above the horizon reads 0 from a table of a model that is positive there
    (before below-horizon bins were filled, about 1 pair in 30 at 16 x 16 x 32 did with
    the nearest bin)."""
    spec = {"model": "microfacet", "distribution": "ggx", "alpha": 0.5, "ior": "Cu"}
    rng = np.random.default_rng(8)
    wi, wo = _hemi(rng, 50000), _hemi(rng, 50000)
    assert np.all(models.from_spec(spec).eval(wi, wo) > 0)
    for shape in ((16, 16, 32), (45, 45, 90)):
        table = models.from_spec({"model": "table", "source": spec, "shape": list(shape),
                                  "interpolation": lookup})
        assert np.all(table.eval(wi, wo) > 0), shape


def test_table_spec_bakes_and_caches():
    spec = {"model": "table", "source": {"model": "lambert", "albedo": 0.3}, "shape": [8, 8, 16],
            "theta_h": "linear"}
    a = models.from_spec(spec)
    b = models.from_spec({**spec, "interpolation": "nearest"})
    assert isinstance(a, HalfAngleTable) and a.theta_h == "linear" and a.shape == (8, 8, 16)
    assert a.values is b.values  # the bake is cached and shared
    assert b.interpolation == "nearest" and a.interpolation == "linear"
    assert a.spec["source"] == {"model": "lambert", "albedo": 0.3}
    names = [m["model"] for m in models.list_models()]
    assert "table" in names and "nbrdf" in names


def test_the_layer_s_models_publish_their_parameter_definitions():
    """list_models() shows the Param objects the specs are checked against, as for the
    analytic models, and a spec is checked through them."""
    from brdf.models.params import Param
    from brdf.tabulate.neural.nbrdf import NeuralMERL
    from brdf.tabulate.neural.onnx_model import NeuralBRDF
    from brdf.tabulate.specs import TABLE_PARAMS

    listed = {m["model"]: m for m in models.list_models()}
    for name, params in (("table", TABLE_PARAMS), ("nbrdf", NeuralMERL.params), ("neural", NeuralBRDF.params)):
        assert all(isinstance(p, Param) for p in params)
        assert listed[name]["parameters"] == [p.describe() for p in params]
    with pytest.raises(ValueError, match=r"table.shape\[1\]: expected an integer"):
        models.from_spec({"model": "table", "source": {"model": "lambert"}, "shape": [8, 8.5, 8]})
    with pytest.raises(ValueError, match="table.source: expected a model spec"):
        models.from_spec({"model": "table", "source": 3})


@pytest.mark.parametrize("spec,match", [
    ({"model": "table"}, "table.path"),
    ({"model": "table", "path": "a.exr", "source": {"model": "lambert"}}, "table.path"),
    ({"model": "table", "source": {"model": "lambert"}, "shape": [8, 8]}, "table.shape"),
    ({"model": "table", "source": {"model": "lambert"}, "shape": [8, 0, 8]}, "table.shape"),
    ({"model": "table", "source": {"model": "lambert"}, "theta_h": "cubic"}, "table.theta_h"),
    ({"model": "table", "source": {"model": "lambert"}, "interpolation": "cubic"}, "table.interpolation"),
    ({"model": "table", "source": {"model": "lambert"}, "colour": 1}, "table.colour"),
    ({"model": "table", "source": {"model": "lambert"}, "weighting": "sin"}, "table.weighting"),
    ({"model": "table", "source": {"model": "nope"}}, "unknown model"),
    ({"model": "table", "path": "/nonexistent/x.exr"}, "no such file"),
    ({"model": "table", "path": "x.txt"}, "unknown table format"),
])
def test_table_spec_errors(spec, match):
    with pytest.raises(ValueError, match=match):
        models.from_spec(spec)


def test_weighting_none_in_a_spec_is_plain_multilinear():
    """``"weighting": "none"`` gives the plain multilinear lookup (scalar reference)."""
    source = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "eta": 1.5}
    spec = {"model": "table", "source": source, "shape": [6, 5, 8]}
    plain = models.from_spec({**spec, "weighting": "none"})
    weighted = models.from_spec(spec)
    assert plain.values is weighted.values and plain.weighting == "none" and weighted.weighting == "cos"
    assert plain.spec["weighting"] == "none" and "weighting" not in weighted.spec
    rng = np.random.default_rng(4)
    wi, wo = _hemi(rng, 200), _hemi(rng, 200)
    ref = np.array([ref_linear(plain.values, "sqrt", a, b, "none") for a, b in zip(wi, wo)])
    assert np.allclose(plain.eval(wi, wo), ref, rtol=1e-6, atol=1e-12)
    assert not np.allclose(weighted.eval(wi, wo), ref, rtol=1e-3)
    # each weighting samples its own lookup
    s = plain.sample(wo, rng.random((200, 3)))
    ok = s.pdf > 0
    assert np.allclose(plain.pdf(s.wi[ok], wo[ok]), s.pdf[ok], rtol=1e-9)


def test_resample_table_to_another_grid():
    src = tabulate.bake({"model": "nbrdf", "material": "green-latex"}, shape=(30, 30, 60), error_pairs=0)
    values = np.array(src.values)
    values[:, 25:, :, :] = -1.0  # not measured near grazing
    src = HalfAngleTable(values)
    out = tabulate.bake(src, shape=(20, 20, 40), theta_h="linear", error_pairs=0)
    assert out.shape == (20, 20, 40) and out.theta_h == "linear"
    # theta_d beyond the measured range: not measured above the horizon; below it the
    # value of the nearest measured bin
    last = out.values[:, 19, :, :]
    above = tabulate.tables.table.above_horizon((20, 20, 40), "linear")[:, 19, :]
    assert np.all(last[above] == -1.0) and above.any()
    assert np.all(last[~above] >= 0) and (~above).any()
    assert np.all(out.values[:, :10, :, :] >= 0)
    same = tabulate.bake(src, shape=(30, 30, 60), error_pairs=0)
    assert np.array_equal(same.values, src.values)


@pytest.mark.parametrize("module", ["nbrdf", "onnx_model"])
def test_parameter_tables_of_the_neural_models_list_their_definitions(module):
    """The module docstring's table has one row per Param: its name first, its range as
    ``[lo, hi]`` where it has one, and its default (``--`` for none) last."""
    import importlib

    mod = importlib.import_module(f"brdf.tabulate.neural.{module}")
    (cls,) = [c for c in vars(mod).values() if isinstance(c, type) and "params" in vars(c)]
    lines = mod.__doc__.splitlines()
    borders = [i for i, line in enumerate(lines) if line.startswith("====")]
    assert len(borders) >= 3 and lines[borders[0] + 1].split() == ["name", "meaning", "unit", "range", "default"]
    rows = {line.split()[0]: line.split() for line in lines[borders[1] + 1:borders[2]]}
    assert set(rows) == {p.name for p in cls.params}
    for p in cls.params:
        row = " ".join(rows[p.name])
        assert rows[p.name][-1] == ("--" if p.default is None else str(p.default)), row
        if p.kind in ("int", "float"):
            assert f"[{p.lo:g}, {p.hi:g}]" in row, row

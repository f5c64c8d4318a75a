"""MERL .binary reader and writer against a reference reader written here from the
format description (MERL's BRDFRead lookup: acos half/difference angles, floor indexing,
phi_d += pi when negative), on real reflectance (neural fits of MERL materials)."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest

from brdf import tabulate
from brdf.tabulate.tables import merl
from brdf.tabulate.tables.table import HalfAngleTable

from merl_data import SCALES, merl_file


@pytest.fixture(scope="session")
def chrome(tmp_path_factory):
    return merl_file(tmp_path_factory, "chrome")


@pytest.fixture(scope="session")
def felt(tmp_path_factory):
    return merl_file(tmp_path_factory, "pink-felt")


def ref_read(path):
    with open(path, "rb") as f:
        data = f.read()
    dims = struct.unpack_from("<3i", data, 0)
    n = dims[0] * dims[1] * dims[2]
    return dims, np.frombuffer(data, dtype="<f8", count=3 * n, offset=12)


def _rotate(v, axis, angle):
    """Rodrigues rotation of rows of v about a fixed axis (MERL's rotate_vector)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    axis = np.broadcast_to(axis, v.shape)
    cross = np.cross(axis, v)
    dot = np.sum(axis * v, axis=1)[:, None]
    return v * c + axis * dot * (1 - c) + cross * s


def ref_lookup(dims, raw, wi, wo):
    """MERL's reference lookup for unit above-horizon wi, wo: RGB, (N, 3)."""
    nh, nd, npd = dims
    h = wi + wo
    h /= np.linalg.norm(h, axis=1)[:, None]
    theta_h = np.arccos(np.clip(h[:, 2], -1, 1))
    phi_h = np.arctan2(h[:, 1], h[:, 0])
    tmp = _rotate(wi, np.array([0.0, 0.0, 1.0]), -phi_h)
    diff = _rotate(tmp, np.array([0.0, 1.0, 0.0]), -theta_h)
    theta_d = np.arccos(np.clip(diff[:, 2], -1, 1))
    phi_d = np.arctan2(diff[:, 1], diff[:, 0])
    # theta_half_index
    t = np.sqrt(np.maximum(theta_h, 0) / (np.pi / 2) * nh * nh)
    ih = np.where(theta_h <= 0, 0, np.clip(t.astype(np.int64), 0, nh - 1))
    jd = np.clip((theta_d / (np.pi * 0.5) * nd).astype(np.int64), 0, nd - 1)
    phi_d = np.where(phi_d < 0, phi_d + np.pi, phi_d)
    kp = np.clip((phi_d / np.pi * npd).astype(np.int64), 0, npd - 1)
    ind = kp + npd * (jd + nd * ih)
    n = nh * nd * npd
    return np.stack([raw[ind + c * n] * SCALES[c] for c in range(3)], axis=1), (theta_h, theta_d, phi_d)


def random_pairs(n, seed):
    rng = np.random.default_rng(seed)
    def hemi(k):
        v = rng.normal(size=(k, 3))
        v /= np.linalg.norm(v, axis=1)[:, None]
        v[:, 2] = np.abs(v[:, 2])
        return v
    wi, wo = hemi(n), hemi(n)
    # a share of near-specular pairs to probe the tiny theta_h bins
    m = n // 4
    wo[:m] = wi[:m] * np.array([-1, -1, 1]) + rng.normal(scale=1e-3, size=(m, 3))
    wo[:m] /= np.linalg.norm(wo[:m], axis=1)[:, None]
    wo[:m, 2] = np.abs(wo[:m, 2])
    ok = (wi[:, 2] > 1e-6) & (wo[:, 2] > 1e-6)
    return wi[ok], wo[ok]


@pytest.mark.parametrize("which", ["chrome", "felt"])
def test_nearest_matches_reference_reader(which, request):
    path = request.getfixturevalue(which)
    dims, raw = ref_read(path)
    table = tabulate.load(path, interpolation="nearest")
    wi, wo = random_pairs(100_000, seed=1)
    ref, (th, td, pd) = ref_lookup(dims, raw, wi, wo)
    got = table.eval(wi, wo)
    # the project's lookup never returns a negative (not measured) value: 0 instead
    expect = np.maximum(ref, 0.0)
    mismatch = np.any(got != expect, axis=1)
    # acos (reference) and atan2 (ours) may round differently exactly at a bin boundary
    u = np.stack([np.sqrt(th / (np.pi / 2)) * 90, td / (np.pi / 2) * 90, pd / np.pi * 180], 1)
    near_edge = np.any(np.abs(u - np.round(u)) < 1e-6, axis=1)
    assert np.all(near_edge[mismatch]), f"{mismatch.sum()} lookups differ away from bin edges"
    assert mismatch.sum() <= 5
    assert np.any(ref < 0), "the file should contain not-measured bins that are hit"


def test_reader_values_and_layout(chrome):
    dims, raw = ref_read(chrome)
    table = tabulate.load(chrome)
    assert dims == (90, 90, 180) and table.shape == (90, 90, 180) and table.channels == 3
    n = 90 * 90 * 180
    rng = np.random.default_rng(3)
    for _ in range(200):
        i, j, k = rng.integers(90), rng.integers(90), rng.integers(180)
        ind = k + 180 * (j + 90 * i)
        for c in range(3):
            assert table.values[i, j, k, c] == raw[ind + c * n] * SCALES[c]
    assert np.all(table.values[table.values < 0] < 0)  # markers stay negative
    assert (table.values < 0).any()


def test_merl_round_trip_bit_exact(chrome, tmp_path):
    out = tmp_path / "copy.binary"
    tabulate.load(chrome).save(out)
    with open(chrome, "rb") as a, open(out, "rb") as b:
        assert a.read() == b.read()


def test_written_values_read_back_exactly(tmp_path):
    # values that MERL's reader can produce (stored * scale) come back bit-exactly
    rng = np.random.default_rng(7)
    stored = rng.lognormal(mean=5, sigma=2, size=(3, 90, 90, 180))
    stored[:, :, 80:, :] = -1.0
    values = np.stack([stored[c] * SCALES[c] for c in range(3)], axis=-1)
    table = HalfAngleTable(values)
    out = tmp_path / "t.binary"
    table.save(out)
    back = tabulate.load(out)
    assert np.array_equal(back.values, values)
    # the file is laid out as the format says
    dims, raw = ref_read(out)
    assert dims == (90, 90, 180)
    assert raw[5 + 180 * (4 + 90 * 3) + 2 * 90 * 90 * 180] * SCALES[2] == values[3, 4, 5, 2]


def test_arbitrary_values_read_back_within_one_ulp(tmp_path):
    # some doubles are no product stored * (1.15/1500): those come back one ulp away
    rng = np.random.default_rng(8)
    values = rng.lognormal(mean=-2, sigma=2, size=(90, 90, 180, 3))
    HalfAngleTable(values).save(tmp_path / "t.binary")
    back = tabulate.load(tmp_path / "t.binary").values
    assert np.all(np.abs(back - values) <= np.spacing(values))
    assert np.mean(back == values) > 0.8


def test_writer_refuses_other_shapes(tmp_path):
    with pytest.raises(ValueError, match="exr"):
        HalfAngleTable(np.ones((8, 8, 16, 3))).save(tmp_path / "x.binary")
    with pytest.raises(ValueError, match="channels"):
        HalfAngleTable(np.ones((90, 90, 180, 1))).save(tmp_path / "x.binary")


def _write(path, header: bytes, body: bytes = b""):
    with open(path, "wb") as f:
        f.write(header + body)
    return str(path)


@pytest.mark.parametrize("header,body,match", [
    (b"", b"", "shorter than the 12-byte header"),
    (struct.pack("<3i", 90, 90, 360), b"", "header dimensions"),
    (struct.pack("<3i", 1 << 30, 1 << 30, 1 << 30), b"\0" * 64, "header dimensions"),
    (struct.pack("<3i", -90, 90, 180), b"", "header dimensions"),
    (struct.pack("<3i", 90, 90, 180), b"\0" * 800, "truncated"),
])
def test_bad_files_are_rejected_naming_the_file(tmp_path, header, body, match):
    path = _write(tmp_path / "bad.binary", header, body)
    with pytest.raises(ValueError, match=match) as e:
        tabulate.load(path)
    assert "bad.binary" in str(e.value)


def test_nan_content_is_rejected(tmp_path):
    body = np.zeros(3 * 90 * 90 * 180)
    body[1234] = np.nan
    path = _write(tmp_path / "nan.binary", struct.pack("<3i", 90, 90, 180), body.astype("<f8").tobytes())
    with pytest.raises(ValueError, match="nan.binary.*NaN"):
        merl.read(path)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.binary"):
        tabulate.load(tmp_path / "nope.binary")
    assert not os.path.exists(tmp_path / "nope.binary")


def test_table_spec_loads_a_merl_file(chrome):
    from brdf import models

    brdf = models.from_spec({"model": "table", "path": chrome, "interpolation": "nearest"})
    assert isinstance(brdf, HalfAngleTable) and brdf.interpolation == "nearest"
    assert brdf.spec["path"] == chrome
    # chrome peaks above 500 /sr in the first theta_h bin
    assert brdf.values[0].max() > 500

"""Table EXR files: layout read back with the OpenEXR binding directly (not our reader),
attributes, bit-exact round trips of float32 values, and clear errors."""

from __future__ import annotations

import json

import numpy as np
import OpenEXR
import pytest

from brdf import tabulate
from brdf.tabulate.tables import exr
from brdf.tabulate.tables.table import HalfAngleTable


def _table(shape=(6, 5, 8), channels=3, seed=0, **kw):
    rng = np.random.default_rng(seed)
    v = rng.random(shape + (channels,)).astype(np.float32).astype(np.float64)
    v[0, 0, 0, :] = -1.0  # a not-measured bin
    return HalfAngleTable(v, **kw)


def test_layout_and_attributes(tmp_path):
    t = _table(theta_h="linear", source={"model": "lambert", "albedo": 0.5})
    t.error = {"metric": "m", "value": 0.00125, "pairs": 10}
    path = tmp_path / "t.exr"
    t.save(path)
    f = OpenEXR.File(str(path), separate_channels=True)
    h = f.header()
    assert h["compression"] == OpenEXR.ZIP_COMPRESSION
    assert h["type"] == OpenEXR.scanlineimage
    assert len(f.parts) == 1
    assert h["brdfFormat"] == "brdf-table/1"
    assert list(h["brdfShape"]) == [6, 5, 8]
    assert h["brdfThetaHalf"] == "linear"
    assert h["units"] == "1/sr"
    assert json.loads(h["brdfSource"]) == {"model": "lambert", "albedo": 0.5}
    assert h["brdfError"] == pytest.approx(0.00125, rel=1e-6)
    assert json.loads(h["brdfErrorInfo"])["pairs"] == 10
    ch = f.channels()
    assert sorted(ch) == ["B", "G", "R"]
    for c, name in enumerate("RGB"):
        px = ch[name].pixels
        assert px.dtype == np.float32 and px.shape == (6 * 5, 8)  # n_theta_h*n_theta_d high, n_phi_d wide
        i, j, k = 4, 3, 7
        assert px[i * 5 + j, k] == np.float32(t.values[i, j, k, c])
    assert ch["R"].pixels[0, 0] == -1.0


def test_round_trip_bit_exact(tmp_path):
    t = _table(shape=(9, 7, 12))
    t.save(tmp_path / "a.exr")
    back = tabulate.load(tmp_path / "a.exr", interpolation="nearest")
    assert np.array_equal(back.values, t.values)
    assert back.theta_h == "sqrt" and back.interpolation == "nearest"
    back.save(tmp_path / "b.exr")
    again = tabulate.load(tmp_path / "b.exr")
    assert np.array_equal(again.values, t.values)


def test_spectral_channels_named_by_wavelength(tmp_path):
    t = _table(channels=4, wavelengths=[450, 550, 600.5, 650])
    t.save(tmp_path / "s.exr")
    names = sorted(OpenEXR.File(str(tmp_path / "s.exr"), separate_channels=True).channels())
    assert names == sorted(["450nm", "550nm", "600_5nm", "650nm"])
    back = tabulate.load(tmp_path / "s.exr")
    assert np.array_equal(back.wavelengths, [450, 550, 600.5, 650])
    assert np.array_equal(back.values, t.values)


def test_bake_records_source_and_error(tmp_path):
    t = tabulate.bake({"model": "lambert", "albedo": [0.2, 0.4, 0.6]}, shape=(8, 8, 16))
    t.save(tmp_path / "l.exr")
    h = OpenEXR.File(str(tmp_path / "l.exr"), header_only=True).header()
    assert json.loads(h["brdfSource"]) == {"model": "lambert", "albedo": [0.2, 0.4, 0.6]}
    assert "brdfError" in h and h["brdfError"] < 1e-3


def test_merl_source_recorded_by_name_and_hash(tmp_path):
    import hashlib

    rng = np.random.default_rng(2)
    HalfAngleTable(rng.random((90, 90, 180, 3))).save(tmp_path / "m.binary")
    t = tabulate.bake(tabulate.load(tmp_path / "m.binary"), shape=(90, 90, 180), error_pairs=0)
    t.save(tmp_path / "m.exr")
    src = json.loads(OpenEXR.File(str(tmp_path / "m.exr"), header_only=True).header()["brdfSource"])
    digest = hashlib.sha256((tmp_path / "m.binary").read_bytes()).hexdigest()
    assert src == {"file": "m.binary", "sha256": digest}


def test_foreign_exr_rejected(tmp_path):
    path = str(tmp_path / "plain.exr")
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"R": np.zeros((4, 4), np.float32)}).write(path)
    with pytest.raises(ValueError, match="plain.exr.*not a BRDF table"):
        tabulate.load(path)


def test_shape_mismatch_rejected(tmp_path):
    path = str(tmp_path / "odd.exr")
    h = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
         "brdfFormat": "brdf-table/1", "brdfShape": np.array([4, 4, 8], np.int32),
         "brdfThetaHalf": "sqrt", "brdfChannels": "R"}
    OpenEXR.File(h, {"R": np.zeros((15, 8), np.float32)}).write(path)
    with pytest.raises(ValueError, match="odd.exr.*needs 8 x 16"):
        tabulate.load(path)


def test_damaged_file_rejected(tmp_path):
    path = tmp_path / "junk.exr"
    path.write_bytes(b"v/1\x01" + b"\0" * 100)
    with pytest.raises(ValueError, match="junk.exr"):
        exr.read(path)

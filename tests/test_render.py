"""The lit sphere (:mod:`brdf.tabulate.render`) and ``brdf render``.

Each image is checked against something built here from the geometry alone: Lambert's
closed form, a per-pixel loop calling ``eval`` in a frame made by other formulas, an own PNG
decoder (the PNG specification: chunks, CRC-32, zlib, the five row filters), the EXR library
reading back, and a baked table against its source within its measured error.
"""

from __future__ import annotations

import json
import math
import os
import struct
import zlib

import numpy as np
import pytest

from brdf import models
from brdf.service.cli import main
from brdf.tabulate import render
from brdf.tabulate.metrics import projected_rmse
from brdf.tabulate.tables.bake import bake

pytestmark = pytest.mark.timeout(300)

GGX = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "ior": "Cu"}
GGX_ANISO = {"model": "microfacet", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4, "ior": "Al"}
PHONG_COPPER = {"model": "phong", "kd": [0.55, 0.27, 0.15], "ks": 0.35, "n": 20.0}


# -- an independent description of the scene ----------------------------------------------
def _light_vector(theta_deg, phi_deg):
    """The documented camera-frame light direction: theta from +z, phi from +x towards +y."""
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    return (math.sin(th) * math.cos(ph), math.sin(th) * math.sin(ph), math.cos(th))


def _scene_lights(light=render.DEFAULT_LIGHT):
    out = [(_light_vector(*light), 1.0)]
    for d, e in render.ENVIRONMENT:
        norm = math.sqrt(sum(c * c for c in d))
        out.append((tuple(c / norm for c in d), e))
    return out


def _pixel_normal(i, j, size):
    """Sphere normal seen by pixel (row i, column j), or None off the disc."""
    x = (j + 0.5) / size * 2.0 - 1.0
    y = -((i + 0.5) / size * 2.0 - 1.0)
    r2 = x * x + y * y
    if r2 >= 1.0:
        return None
    return (x, y, math.sqrt(1.0 - r2))


def _dot(a, b):
    return sum(p * q for p, q in zip(a, b))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _frame(n):
    """Tangent along world x projected on the tangent plane, as (n x e_x) x n, normalised."""
    t = _cross(_cross(n, (1.0, 0.0, 0.0)), n)
    norm = math.sqrt(_dot(t, t))
    t = tuple(c / norm for c in t)
    return t, _cross(n, t)


def test_documented_environment():
    # nine lights, all unit directions, 0.55 of sky above and 0.12 of ground below
    assert len(render.ENVIRONMENT) == 9
    for d, _ in render.ENVIRONMENT:
        assert math.isclose(math.sqrt(_dot(d, d)), 1.0, rel_tol=1e-12)
    sky = sum(e for d, e in render.ENVIRONMENT if d[1] > 0)
    ground = sum(e for d, e in render.ENVIRONMENT if d[1] < 0)
    assert math.isclose(sky, 0.55) and math.isclose(ground, 0.12)


@pytest.mark.parametrize("size,light", [(64, None), (33, (70.0, -20.0)), (40, (120.0, 90.0))])
def test_lambert_closed_form(size, light):
    rho = np.array([0.2, 0.5, 0.8])
    image = render.lit_sphere(models.from_spec({"model": "lambert", "albedo": rho.tolist()}),
                              size=size, light=light)
    assert image.shape == (size, size, 3) and image.dtype == np.float32
    lights = _scene_lights(render.DEFAULT_LIGHT if light is None else light)
    expected = np.zeros((size, size, 3))
    for i in range(size):
        for j in range(size):
            n = _pixel_normal(i, j, size)
            if n is not None:
                expected[i, j] = rho / math.pi * sum(max(0.0, _dot(n, d)) * e for d, e in lights)
    np.testing.assert_allclose(image, expected, rtol=2e-6, atol=1e-9)


def test_key_light_alone_peaks_where_the_normal_faces_it():
    size = 129  # odd: the centre pixel sees n = +z
    image = render.lit_sphere(models.from_spec({"model": "lambert", "albedo": 1.0}), size=size,
                              light=(0.0, 0.0), environment=())
    assert math.isclose(float(image[64, 64, 0]), 1.0 / math.pi, rel_tol=1e-6)
    assert image[..., 0].max() == image[64, 64, 0]


@pytest.mark.parametrize("spec", [GGX, GGX_ANISO], ids=["ggx", "ggx-anisotropic"])
def test_slow_per_pixel_reference(spec):
    size = 16
    brdf = models.from_spec(spec)
    image = render.lit_sphere(brdf, size=size)
    expected = np.zeros((size, size, brdf.channels))
    for i in range(size):
        for j in range(size):
            n = _pixel_normal(i, j, size)
            if n is None:
                continue
            t, b = _frame(n)
            wo = np.array([t[2], b[2], n[2]])  # the viewer +z, in the local frame
            for d, e in _scene_lights():
                wi = np.array([_dot(d, t), _dot(d, b), _dot(d, n)])
                if wi[2] > 0:
                    expected[i, j] += brdf.eval(wi, wo)[0] * wi[2] * e
    assert expected.max() > 0
    np.testing.assert_allclose(image, expected, rtol=1e-5, atol=1e-7)


def test_anisotropy_follows_the_documented_tangent():
    # swapping alpha_u and alpha_v is a 90 degree turn of the tangent: a different image
    swapped = dict(GGX_ANISO, alpha_u=GGX_ANISO["alpha_v"], alpha_v=GGX_ANISO["alpha_u"])
    a = render.lit_sphere(models.from_spec(GGX_ANISO), size=32)
    b = render.lit_sphere(models.from_spec(swapped), size=32)
    assert render.image_error(b, a) > 0.1


def test_outside_disc_zero_and_deterministic():
    brdf = models.from_spec(PHONG_COPPER)
    a = render.lit_sphere(brdf, size=48)
    b = render.lit_sphere(models.from_spec(PHONG_COPPER), size=48)
    assert a.tobytes() == b.tobytes()
    outside = np.array([[_pixel_normal(i, j, 48) is None for j in range(48)] for i in range(48)])
    assert np.array_equal(render.disc_mask(48), ~outside)
    assert np.all(a[outside] == 0)
    assert np.all(np.isfinite(a)) and np.all(a >= 0)
    assert np.all(a[~outside].sum(axis=1) > 0)  # every sphere pixel sees some light


def test_spectral_channels():
    spec = {"model": "microfacet", "distribution": "ggx", "alpha": 0.2, "ior": "Au",
            "wavelengths": [450, 550, 650, 700]}
    brdf = models.from_spec(spec)
    image = render.lit_sphere(brdf, size=24)
    assert image.shape == (24, 24, brdf.channels) == (24, 24, 4)
    rgb = render.to_display(image)
    assert rgb.shape == (24, 24, 3) and np.array_equal(rgb[..., 0], rgb[..., 2])  # grey


@pytest.mark.parametrize("bad", [7, 2049, 0, -5, 3.5, True, "64"])
def test_bad_size(bad):
    with pytest.raises(ValueError, match="size"):
        render.lit_sphere(models.from_spec(GGX), size=bad)


@pytest.mark.parametrize("bad", [(181.0, 0.0), (-1.0, 0.0), (float("nan"), 0.0), (10.0,), "ab", None, (1, 2, 3)])
def test_bad_light(bad):
    with pytest.raises(ValueError, match="light"):
        render.check_light(bad)


# -- error ------------------------------------------------------------------------------------
def test_image_error():
    ref = render.lit_sphere(models.from_spec(PHONG_COPPER), size=32)
    assert render.image_error(ref, ref) == 0.0
    for e in (0.01, 0.25, -0.1):
        assert math.isclose(render.image_error(ref * (1 + e), ref), abs(e), rel_tol=1e-5)
    assert render.image_error(ref, np.zeros_like(ref)) == math.inf
    assert render.image_error(np.zeros_like(ref), np.zeros_like(ref)) == 0.0
    with pytest.raises(ValueError, match="shape"):
        render.image_error(ref[:16], ref)
    # by hand: luminance with Rec. 709 weights over the disc
    other = render.lit_sphere(models.from_spec(GGX), size=32)
    w = np.array([0.2126, 0.7152, 0.0722])
    disc = render.disc_mask(32)
    y, y2 = ref[disc].astype(np.float64) @ w, other[disc].astype(np.float64) @ w
    expected = math.sqrt(np.sum((y2 - y) ** 2) / np.sum(y ** 2))
    assert math.isclose(render.image_error(other, ref), expected, rel_tol=1e-9)
    # the per-pixel terms have that RMS over the disc, and are 0 off it
    e = render.error_image(other, ref)
    assert math.isclose(float(np.sqrt(np.mean(e[disc].astype(np.float64) ** 2))), expected, rel_tol=1e-5)
    assert np.all(e[~disc] == 0)


def test_false_colour_scale():
    e = np.zeros((32, 32))
    disc = render.disc_mask(32)
    e[disc] = np.geomspace(1e-6, 10.0, disc.sum())
    rgb = render.false_colour(e)
    assert rgb.shape == (32, 32, 3) and rgb.dtype == np.uint8
    assert np.all(rgb[~disc] == 0)
    stops = render.FALSE_COLOUR_STOPS
    values = e[disc]
    assert np.all(rgb[disc][values <= 1e-4] == stops[0])
    assert np.all(rgb[disc][values >= 1.0] == stops[-1])
    # a decade maps to a fixed step: the stop for 1e-4 * 10^(4 k / 6)
    for k in range(len(stops)):
        one = np.full((8, 16), 10.0 ** (-4 + 4 * k / (len(stops) - 1)))
        np.testing.assert_array_equal(render.false_colour(one)[0, 0], stops[k])
    assert np.all(render.false_colour(np.full((8, 16), np.nan)) == 255)


# -- display and files ---------------------------------------------------------------------
def test_to_display():
    image = render.lit_sphere(models.from_spec(PHONG_COPPER), size=32)
    rgb = render.to_display(image)
    assert rgb.shape == (32, 32, 3) and rgb.dtype == np.uint8
    assert np.array_equal(render.to_display(image * 7.0), rgb)  # auto exposure
    assert np.all(rgb[~render.disc_mask(32)] == 0)
    # the documented chain at one pixel: exposure, extended Reinhard (w = 1.5), sRGB
    k = 0.5
    x = image[16, 10].astype(np.float64) * k
    mapped = np.minimum(x * (1 + x / 2.25) / (1 + x), 1.0)
    srgb = np.where(mapped <= 0.0031308, 12.92 * mapped, 1.055 * mapped ** (1 / 2.4) - 0.055)
    np.testing.assert_array_equal(render.to_display(image, exposure=k)[16, 10], np.round(srgb * 255))
    assert np.all(render.to_display(np.full((4, 4, 3), 100.0), exposure=1.0) == 255)
    grey = render.to_display(image[..., :1])
    assert np.array_equal(grey[..., 0], grey[..., 1])


def _decode_png(data: bytes) -> np.ndarray:
    """8-bit RGB PNG (colour type 2, no interlace) to uint8 (H, W, 3), per ISO/IEC 15948."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    at, idat, header, kinds = 8, b"", None, []
    while at < len(data):
        (length,) = struct.unpack(">I", data[at:at + 4])
        kind, body = data[at + 4:at + 8], data[at + 8:at + 8 + length]
        (crc,) = struct.unpack(">I", data[at + 8 + length:at + 12 + length])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
        kinds.append(kind)
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        at += 12 + length
    assert kinds[0] == b"IHDR" and kinds[-1] == b"IEND" and at == len(data)
    w, h, depth, colour, _, _, interlace = header
    assert (depth, colour, interlace) == (8, 2, 0)
    raw = zlib.decompress(idat)
    stride = 3 * w
    assert len(raw) == h * (stride + 1)
    out = np.zeros((h, stride), dtype=np.int64)
    prev = [0] * stride
    for r in range(h):
        ftype, line = raw[r * (stride + 1)], raw[r * (stride + 1) + 1:(r + 1) * (stride + 1)]
        cur = [0] * stride
        for x in range(stride):
            a = cur[x - 3] if x >= 3 else 0
            b = prev[x]
            c = prev[x - 3] if x >= 3 else 0
            if ftype == 0:
                pred = 0
            elif ftype == 1:
                pred = a
            elif ftype == 2:
                pred = b
            elif ftype == 3:
                pred = (a + b) // 2
            elif ftype == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            else:
                raise AssertionError(f"filter type {ftype}")
            cur[x] = (line[x] + pred) & 0xFF
        out[r] = cur
        prev = cur
    return out.reshape(h, w, 3).astype(np.uint8)


def test_png_round_trip(tmp_path):
    image = render.lit_sphere(models.from_spec(PHONG_COPPER), size=40)
    path = tmp_path / "sphere.png"
    render.write_png(path, image)
    decoded = _decode_png(path.read_bytes())
    np.testing.assert_array_equal(decoded, render.to_display(image))
    assert sorted(os.listdir(tmp_path)) == ["sphere.png"]
    # a uint8 picture (false colour) is written as it is, non-square too
    pic = np.arange(5 * 7 * 3, dtype=np.uint8).reshape(5, 7, 3)
    render.write_png(tmp_path / "pic.png", pic)
    np.testing.assert_array_equal(_decode_png((tmp_path / "pic.png").read_bytes()), pic)


def test_png_read_by_matplotlib(tmp_path):
    mpimg = pytest.importorskip("matplotlib.image", reason="matplotlib (the plot extra) not installed")
    image = render.lit_sphere(models.from_spec(GGX), size=24)
    render.write_png(tmp_path / "g.png", image)
    back = mpimg.imread(tmp_path / "g.png")
    np.testing.assert_array_equal(np.round(back[..., :3] * 255).astype(np.uint8), render.to_display(image))


def test_exr_round_trip(tmp_path):
    import OpenEXR

    image = render.lit_sphere(models.from_spec(GGX), size=32)
    path = tmp_path / "g.exr"
    render.write_exr(path, image, metadata={"brdfLight": [45, 135]})
    f = OpenEXR.File(str(path), separate_channels=True)
    channels = f.channels()
    assert sorted(channels) == ["B", "G", "R"]
    for c, name in enumerate("RGB"):
        px = np.asarray(channels[name].pixels)
        assert px.dtype == np.float32
        np.testing.assert_array_equal(px, image[..., c])
    assert f.header()["brdfImage"] == "lit-sphere/1"
    assert json.loads(f.header()["brdfLight"]) == [45, 135]
    render.write_exr(tmp_path / "s.exr", image[..., :2], wavelengths=[450, 550.5])
    assert sorted(OpenEXR.File(str(tmp_path / "s.exr"), separate_channels=True).channels()) == \
        ["450nm", "550_5nm"]
    assert sorted(os.listdir(tmp_path)) == ["g.exr", "s.exr"]


def test_failed_write_leaves_old_file_and_no_partial(tmp_path, monkeypatch):
    path = tmp_path / "x.png"
    path.write_bytes(b"old")

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError):
        render.write_png(path, np.zeros((8, 8, 3), dtype=np.uint8))
    assert path.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["x.png"]


# -- a table renders like its source --------------------------------------------------------
def test_table_renders_like_its_source():
    """A table's image error is of the order of its error E, and falls with E.

    E weighs errors over uniform (wi, wo) pairs by cos theta_i cos theta_o; the sphere sees a
    2D slice of those pairs (wo at each normal, a few fixed wi) weighted by the lights, so the
    two are not equal but agree in size: over GGX, Cook-Torrance and Oren-Nayar tables from
    16 x 16 x 32 to 90 x 90 x 180, image error / E lay between 0.15 and 2.5. The bound asserted
    is 0.05 E <= image error <= 3 E, with E measured here on 2^18 independent pairs.
    """
    source = models.from_spec(GGX)
    reference = render.lit_sphere(source, size=64)
    errors = []
    for shape in ((16, 16, 32), (32, 32, 64)):
        table = bake(source, shape=shape, error_pairs=0)
        e = projected_rmse(table, source, n=1 << 18, seed=7)
        img = render.image_error(render.lit_sphere(table, size=64), reference)
        assert 0.05 * e <= img <= 3.0 * e, (shape, e, img)
        errors.append(img)
    assert errors[1] < errors[0] / 2  # a finer table is closer


# -- the command ----------------------------------------------------------------------------
def _one_line_error(capsys):
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("brdf: error:"), err
    return err[0]


def test_cli_render_catalog_id(tmp_path, capsys):
    png, exr = tmp_path / "c.png", tmp_path / "c.exr"
    assert main(["render", "copper-phong", "--out", str(png), "--exr", str(exr), "--size", "32"]) == 0
    expected = render.lit_sphere(models.from_spec(PHONG_COPPER), size=32)  # the catalog's spec
    np.testing.assert_array_equal(_decode_png(png.read_bytes()), render.to_display(expected))
    import OpenEXR

    r = np.asarray(OpenEXR.File(str(exr), separate_channels=True).channels()["R"].pixels)
    np.testing.assert_array_equal(r, expected[..., 0])
    assert sorted(os.listdir(tmp_path)) == ["c.exr", "c.png"]


def test_cli_render_spec_file_and_light(tmp_path):
    spec = tmp_path / "m.json"
    spec.write_text(json.dumps({"id": "grey", "spec": {"model": "lambert", "albedo": 0.5}}))
    png = tmp_path / "m.png"
    assert main(["render", str(spec), "--out", str(png), "--light", "60,-45", "--size", "16"]) == 0
    expected = render.lit_sphere(models.from_spec({"model": "lambert", "albedo": 0.5}), size=16,
                                 light=(60, -45))
    np.testing.assert_array_equal(_decode_png(png.read_bytes()), render.to_display(expected))


@pytest.mark.parametrize("argv,word", [
    (["copper-phong", "--light", "45"], "--light"),
    (["copper-phong", "--light", "200,0"], "--light"),
    (["copper-phong", "--light", "a,b"], "--light"),
    (["copper-phong", "--size", "5000"], "--size"),
    (["copper-phong", "--size", "big"], "--size"),
    (["no-such-material"], "no-such-material"),
    (["missing.json"], "missing.json"),
    (["copper-phong", "--exr", "x.txt"], "--exr"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, argv, word):
    out = tmp_path / "x.png"
    assert main(["render", *argv, "--out", str(out)]) == 2
    assert word in _one_line_error(capsys)
    assert os.listdir(tmp_path) == []


def test_cli_unwritable_output(tmp_path, capsys):
    assert main(["render", "copper-phong", "--out", str(tmp_path / "nope" / "x.png"), "--size", "16"]) == 2
    assert "--out" in _one_line_error(capsys)
    assert main(["render", "copper-phong", "--out", str(tmp_path / "x.jpg"), "--size", "16"]) == 2
    assert "--out" in _one_line_error(capsys)
    assert os.listdir(tmp_path) == []


def test_cli_failed_exr_write_leaves_nothing_partial(tmp_path, capsys, monkeypatch):
    import OpenEXR

    exr = tmp_path / "c.exr"
    exr.write_bytes(b"old")

    class Failing:
        def __init__(self, header, channels):
            pass

        def write(self, path):
            with open(path, "wb") as f:
                f.write(b"half")
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(OpenEXR, "File", Failing)
    rc = main(["render", "copper-phong", "--out", str(tmp_path / "c.png"), "--exr", str(exr), "--size", "16"])
    assert rc == 2
    assert "--exr" in _one_line_error(capsys)
    assert exr.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["c.exr"]  # no PNG without its EXR, no temporary files


def test_side_by_side_tool(tmp_path):
    import importlib.util

    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tools", "render_spheres.py")
    spec = importlib.util.spec_from_file_location("render_spheres", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    out = tmp_path / "pair.png"
    assert tool.main(["copper-phong", "copper-cook-torrance", "--out", str(out), "--size", "16"]) == 0
    picture = _decode_png(out.read_bytes())
    assert picture.shape == (16, 16 + tool.GAP + 16, 3)
    left = render.lit_sphere(models.from_spec(PHONG_COPPER), size=16)
    right = render.lit_sphere(render.resolve("copper-cook-torrance")[1], size=16)
    k = render.auto_exposure(np.concatenate([left, right], axis=1))
    np.testing.assert_array_equal(picture[:, :16], render.to_display(left, exposure=k))
    np.testing.assert_array_equal(picture[:, -16:], render.to_display(right, exposure=k))
    assert np.all(picture[:, 16:16 + tool.GAP] == 128)

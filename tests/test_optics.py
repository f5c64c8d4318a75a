"""Named optical constants, the spectral reduction to RGB and models.optics.Fresnel.

References: published optical constants (Johnson & Christy 1972 Table I; SCHOTT n_d;
Malitson; Hale & Querry; Devore; Phillip & Taft), the IEC 61966-2-1 sRGB matrix, and an
independent spectral integration written here (scipy Simpson rule on the 1 nm grid of the
package CSV files, Fresnel equations from Snell's law) against the module's trapezoidal
reduction and interpolated table.
"""

import subprocess
import sys
from importlib import resources

import numpy as np
import pytest
from scipy.integrate import simpson

from brdf.models import optics

METALS = ["Cu", "Au", "Ag", "Al", "Cr", "Fe", "Ni", "Ti", "Pt", "W"]
DIELECTRICS = ["N-BK7", "SiO2", "H2O", "Al2O3", "C", "TiO2", "Si3N4"]


def _csv(*parts):
    """A package data file read independently of models.optics (header lines skipped)."""
    path = resources.files("brdf.models").joinpath("data", *parts)
    lines = path.read_text(encoding="utf-8").splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    return np.loadtxt(lines[header + 1:], delimiter=",", ndmin=2)


def _fresnel_snell(cos_i, n):
    """Vectorised unpolarised reflectance (Snell's law form, decaying branch); cos (M,), n (L,)."""
    c = cos_i[:, None]
    sin_t = np.sqrt(1.0 - c * c) / n[None, :]
    cos_t = np.sqrt(1.0 - sin_t * sin_t + 0j)
    flip = (n * cos_t).imag < 0
    cos_t = np.where(flip, -cos_t, cos_t)
    r_s = (c - n * cos_t) / (c + n * cos_t)
    r_p = (n * c - cos_t) / (n * c + cos_t)
    return 0.5 * (np.abs(r_s) ** 2 + np.abs(r_p) ** 2)


IEC_SRGB = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]])


def _independent_rgb(material, cos):
    """F_rgb(cos) by Simpson integration over 360-830 nm, white-balanced as documented."""
    cmf = _csv("cie", "cie1931_2deg_cmf.csv")
    d65 = _csv("cie", "cie_d65_spd.csv")
    nk = _csv("ior", f"{material}.csv")
    lam = cmf[:, 0]
    s = np.interp(lam, d65[:, 0], d65[:, 1])
    n = np.interp(lam, nk[:, 0], nk[:, 1]) + 1j * np.interp(lam, nk[:, 0], nk[:, 2])
    f = _fresnel_snell(np.asarray(cos, float), n)  # (M, L)
    xyz = simpson(f[:, None, :] * (cmf[:, 1:].T * s)[None], x=lam, axis=-1)  # (M, 3)
    white = simpson(cmf[:, 1:].T * s, x=lam, axis=-1)
    m = optics.xyz_to_linear_srgb_matrix()
    return np.clip((xyz @ m.T) / (m @ white), 0.0, 1.0)


# -- data -------------------------------------------------------------------------------
def test_copper_reference_values():
    # Johnson & Christy 1972, linearly interpolated (values quoted to 3 decimals)
    n, k = optics.index_at("Cu", [450.0, 550.0, 650.0])
    np.testing.assert_allclose(n, [1.240, 1.007, 0.238], atol=5e-4)
    np.testing.assert_allclose(k, [2.393, 2.582, 3.626], atol=5e-4)


@pytest.mark.parametrize("name,lam,n,k", [
    # Johnson & Christy 1972, Table I (1.88 eV = 659.5 nm, 2.26 eV = 548.6 nm)
    ("Au", 548.6, 0.43, 2.455), ("Au", 659.5, 0.14, 3.697),
    ("Ag", 548.6, 0.06, 3.586), ("Ag", 659.5, 0.05, 4.483),
])
def test_noble_metal_published_values(name, lam, n, k):
    got = optics.index_at(name, lam)
    np.testing.assert_allclose([got[0][0], got[1][0]], [n, k], atol=1e-9)


@pytest.mark.parametrize("name,lam,n,tol", [
    ("glass", 587.5618, 1.5168, 5e-5),   # SCHOTT N-BK7 n_d
    ("SiO2", 587.5618, 1.4585, 5e-5),    # Malitson 1965, fused silica n_d
    ("sapphire", 589.3, 1.7682, 3e-4),   # Malitson 1962, ordinary ray
    ("water", 589.3, 1.333, 1e-3),       # Hale & Querry 1973, 25 C
    ("diamond", 589.3, 2.417, 1e-3),
    ("rutile", 589.3, 2.613, 1e-3),      # Devore 1951, ordinary ray
])
def test_dielectric_published_values(name, lam, n, tol):
    got_n, got_k = optics.index_at(name, lam)
    assert abs(got_n[0] - n) < tol
    assert 0.0 <= got_k[0] < 1e-6


def test_catalogue_lists_every_required_material():
    mats = {m["name"]: m for m in optics.list_materials()}
    for name in METALS + DIELECTRICS + ["Si"]:
        assert name in mats, name
        m = mats[name]
        assert m["reference"] and m["source"].startswith("refractiveindex.info")
        lo, hi = m["wavelength_range_nm"]
        assert lo <= (430.0 if name == "TiO2" else 360.0) and hi >= 830.0
    assert all(mats[name]["kind"] == "metal" for name in METALS)
    assert all(mats[name]["kind"] == "dielectric" for name in DIELECTRICS)
    assert not any("Werner" in m["source"] for m in mats.values())


def test_names_are_case_insensitive_with_aliases():
    assert optics.resolve("cu") == optics.resolve("COPPER") == "Cu"
    assert optics.resolve("Glass") == "N-BK7"
    assert optics.resolve("Fused-Silica") == "SiO2"
    with pytest.raises(ValueError, match=r"unknown material 'unobtainium'.*Cu.*N-BK7"):
        optics.resolve("unobtainium")


def test_index_outside_data_range_names_the_range():
    with pytest.raises(ValueError, match=r"TiO2: optical constants cover 430-1000 nm; wavelength 400 nm"):
        optics.index_at("TiO2", [500.0, 400.0])
    with pytest.raises(ValueError, match="outside"):
        optics.index_at("Cu", [np.nan])


def test_index_interpolates_linearly_between_samples():
    nk = _csv("ior", "Cu.csv")
    mid = 0.5 * (nk[10, 0] + nk[11, 0])
    n, k = optics.index_at("Cu", [nk[10, 0], mid])
    np.testing.assert_allclose(n, [nk[10, 1], 0.5 * (nk[10, 1] + nk[11, 1])], rtol=1e-12)
    np.testing.assert_allclose(k, [nk[10, 2], 0.5 * (nk[10, 2] + nk[11, 2])], rtol=1e-12)


# -- colorimetry ------------------------------------------------------------------------
def test_srgb_matrix_matches_the_standard():
    m = optics.xyz_to_linear_srgb_matrix()
    np.testing.assert_allclose(m, IEC_SRGB, atol=5e-4)
    x, y = 0.3127, 0.3290
    np.testing.assert_allclose(m @ [x / y, 1.0, (1 - x - y) / y], 1.0, atol=1e-12)


def test_d65_white_maps_to_srgb_white():
    cmf = _csv("cie", "cie1931_2deg_cmf.csv")
    d65 = _csv("cie", "cie_d65_spd.csv")
    lam = cmf[:, 0]
    xyz = simpson(cmf[:, 1:].T * np.interp(lam, d65[:, 0], d65[:, 1]), x=lam, axis=-1)
    xyz /= xyz[1]
    np.testing.assert_allclose(xyz, [0.95047, 1.0, 1.08883], atol=5e-5)  # CIE 015 D65 white
    np.testing.assert_allclose(optics.xyz_to_linear_srgb_matrix() @ xyz, 1.0, atol=5e-4)


@pytest.mark.parametrize("c", [0.0, 0.25, 1.0, 3.0])
def test_constant_spectrum_maps_to_grey(c):
    lam, _ = optics.spectral_weights()
    assert lam[0] == 360.0 and lam[-1] == 830.0 and lam.size == 471
    np.testing.assert_allclose(optics.reduce_to_rgb(np.full(lam.size, c)), [c, c, c], rtol=1e-14, atol=1e-15)


def test_reduction_is_linear_and_checks_its_grid():
    lam, _ = optics.spectral_weights()
    a = np.sin(lam / 37.0) ** 2
    b = np.exp(-((lam - 550.0) / 40.0) ** 2)
    np.testing.assert_allclose(optics.reduce_to_rgb(np.stack([a, b, 2 * a + b])),
                               np.stack([optics.reduce_to_rgb(a), optics.reduce_to_rgb(b),
                                         2 * optics.reduce_to_rgb(a) + optics.reduce_to_rgb(b)]), atol=1e-14)
    with pytest.raises(ValueError, match="471"):
        optics.reduce_to_rgb(np.ones(100))


@pytest.mark.parametrize("material", METALS + DIELECTRICS + ["Si"])
def test_rgb_table_matches_independent_integration(material):
    # measured agreement <= 1.6e-5 (table interpolation + trapezoid vs Simpson); leaving out
    # the white balance alone would differ by 2.4e-4
    cos = np.array([0.0, 0.01, 0.0437, 0.1, 0.2571, 0.5, 0.7, 0.9, 0.99, 1.0])
    f = optics.fresnel_from_params("test", material, None, None, None, 3)
    ref = _independent_rgb(material, cos)
    np.testing.assert_allclose(f(cos), ref, atol=5e-5)


def test_metal_colours():
    f0 = {m: optics.fresnel_from_params("test", m, None, None, None, 3).f0 for m in METALS}
    for m in ("Cu", "Au"):  # reddish / yellowish
        r, g, b = f0[m]
        assert r > g > b, (m, f0[m])
    for m in ("Ag", "Al"):  # bright and nearly neutral
        assert f0[m].min() > 0.9 and np.ptp(f0[m]) < 0.03, (m, f0[m])
    for m in METALS:
        assert np.all((f0[m] > 0.3) & (f0[m] <= 1.0)), (m, f0[m])


# -- fresnel_from_params and Fresnel ------------------------------------------------------
def test_named_rgb_gives_cached_table():
    f = optics.fresnel_from_params("microfacet", "copper", None, None, None, 3)
    assert f.mode == optics.TABLE and f.table.shape == (optics.TABLE_SIZE, 3) and f.channels == 3
    assert f.eta is None and f.k is None and "Cu" in f.source
    assert optics.rgb_table("Cu") is optics.rgb_table("Cu")
    f.table[:] = 0.0  # a Fresnel owns its copy; the cache is untouched
    assert optics.rgb_table("Cu")[-1, 0] > 0.9
    g = optics.fresnel_from_params("microfacet", "Cu", None, None, None, 3)
    np.testing.assert_array_equal(g.table, optics.rgb_table("Cu"))


def test_named_with_wavelengths_gives_exact_mode():
    lam = np.array([450.0, 550.0, 650.0, 700.0])
    f = optics.fresnel_from_params("microfacet", "Au", None, None, lam, 4)
    assert f.mode == optics.EXACT and f.channels == 4
    n, k = optics.index_at("Au", lam)
    np.testing.assert_array_equal(f.eta, n)
    np.testing.assert_array_equal(f.k, k)
    np.testing.assert_allclose(f.f0, ((n - 1) ** 2 + k**2) / ((n + 1) ** 2 + k**2), rtol=1e-12)
    with pytest.raises(ValueError, match=r"microfacet\.ior: TiO2: optical constants cover 430-1000 nm"):
        optics.fresnel_from_params("microfacet", "TiO2", None, None, [400.0], 1)


def test_numbers_give_exact_mode():
    f = optics.fresnel_from_params("m", None, np.array([1.5, 1.6, 1.7]), None, None, 3)
    assert f.mode == optics.EXACT
    np.testing.assert_array_equal(f.k, 0.0)
    f = optics.fresnel_from_params("m", None, 0.2, 3.0, None, 3)
    np.testing.assert_array_equal(f.eta, [0.2] * 3)
    np.testing.assert_array_equal(f.k, [3.0] * 3)


def test_parameter_errors_name_the_field():
    with pytest.raises(ValueError, match=r"^m\.ior: .*not both"):
        optics.fresnel_from_params("m", "Cu", 1.5, None, None, 3)
    with pytest.raises(ValueError, match=r"^m\.ior: unknown material 'brass' .*Ag.*Cu.*W"):
        optics.fresnel_from_params("m", "brass", None, None, None, 3)
    with pytest.raises(ValueError, match=r"^m\.eta: "):
        optics.fresnel_from_params("m", None, None, 2.0, None, 3)
    with pytest.raises(ValueError, match=r"^m\.ior: missing"):
        optics.fresnel_from_params("m", None, None, None, None, 3)
    with pytest.raises(ValueError, match=r"^m\.eta: must be > 0"):
        optics.fresnel_from_params("m", None, [1.5, 0.0, 1.5], None, None, 3)
    with pytest.raises(ValueError, match=r"^m\.k: must be >= 0"):
        optics.fresnel_from_params("m", None, 1.5, -1.0, None, 3)


def test_default_ior():
    f = optics.fresnel_from_params("m", None, None, None, None, 3, default_ior="Cu")
    np.testing.assert_array_equal(f.table, optics.rgb_table("Cu"))
    f = optics.fresnel_from_params("m", None, None, None, None, 3, default_ior=1.5)
    assert f.mode == optics.EXACT
    np.testing.assert_allclose(f.f0, 0.04)


def test_table_interpolation_and_kernel_data():
    table = np.array([[1.0, 1.0], [0.5, 0.2], [0.1, 0.0]])
    f = optics.Fresnel(table=table)
    c = np.array([0.0, 0.25, 0.5, 0.75, 1.0, -1.0, 2.0, np.nan])
    np.testing.assert_allclose(f(c), [[1, 1], [0.75, 0.6], [0.5, 0.2], [0.3, 0.1], [0.1, 0.0],
                                      [1, 1], [0.1, 0.0], [1, 1]])
    mode, eta, k, tab = f.kernel_data()
    assert mode == optics.TABLE == 1 and eta.shape == k.shape == (2,)
    assert tab.flags.c_contiguous and tab.dtype == np.float64
    np.testing.assert_array_equal(tab, table)

    g = optics.Fresnel(eta=[0.238, 1.5], k=[3.626, 0.0])
    mode, eta, k, tab = g.kernel_data()
    assert mode == optics.EXACT == 0 and tab.shape == (2, 2)
    np.testing.assert_array_equal(eta, [0.238, 1.5])
    assert g(np.linspace(0, 1, 7)).shape == (7, 2)
    with pytest.raises(ValueError):
        optics.Fresnel()
    with pytest.raises(ValueError):
        optics.Fresnel(table=[[1.2, 0.5], [0.5, 0.5]])


def test_import_reads_no_data():
    code = ("import brdf.models.optics as o; "
            "print(o._catalogue.cache_info().currsize, o._cie.cache_info().currsize)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["0", "0"]

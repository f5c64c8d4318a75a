"""Rusinkiewicz half/difference coordinates (compiled: models.kernels.halfdiff): against
direct geometric definitions, the numpy reference (tests/reference_halfdiff.py), round
trips, reciprocity, and the ill-conditioned cases (theta_h ~ 0, theta_d = 0, wi = -wo)."""

from __future__ import annotations

import numpy as np
import pytest

import reference_halfdiff as ref
from brdf.models.halfdiff import fold_phi_d, from_halfdiff, half_diff_vectors, to_halfdiff


def _hemi(rng, n):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v[:, 2] = np.abs(v[:, 2])
    return v


def test_against_geometric_definition():
    rng = np.random.default_rng(0)
    wi, wo = _hemi(rng, 5000), _hemi(rng, 5000)
    th, ph, td, pd = to_halfdiff(wi, wo)
    h = wi + wo
    h /= np.linalg.norm(h, axis=1)[:, None]
    # theta_h: angle of h from the normal; phi_h its azimuth; theta_d: angle between wi and h
    assert np.allclose(np.cos(th), h[:, 2], atol=1e-12)
    assert np.allclose(np.cos(td), np.sum(wi * h, axis=1), atol=1e-12)
    assert np.allclose(np.cos(ph), h[:, 0] / np.hypot(h[:, 0], h[:, 1]), atol=1e-9)
    # phi_d: azimuth of wi about h, measured from the plane (normal, h)
    t = np.cross(np.array([0.0, 0.0, 1.0]), h)  # the binormal direction R_z(phi_h) y
    t /= np.linalg.norm(t, axis=1)[:, None]
    s = np.cross(t, h)  # R_z(phi_h) R_y(theta_h) x
    assert np.allclose(np.arctan2(np.sum(wi * t, 1), np.sum(wi * s, 1)), pd, atol=1e-9)


def test_against_the_numpy_reference():
    """Both compute the same construction with different operation orders (reciprocals
    against divisions, hypot against sqrt of the sum): the angles agree to a few ulp of
    pi, on random pairs, broadcast shapes and wi = -wo."""
    rng = np.random.default_rng(3)
    wi, wo = _hemi(rng, 3000), _hemi(rng, 3000)
    wo[::50] = -wi[::50]
    tol = 16 * np.finfo(float).eps * np.pi
    for a, b in ((wi, wo), (wi[:1], wo), (wi.reshape(30, 100, 3), wo.reshape(30, 100, 3)), (wi[0], wo[0])):
        for got, want in zip(to_halfdiff(a, b), ref.to_halfdiff(a, b)):
            assert got.shape == want.shape
            np.testing.assert_allclose(got, want, rtol=0, atol=tol)
    angles = (rng.random((20, 50)) * np.pi / 2, rng.uniform(-np.pi, np.pi, (20, 50)),
              rng.random((20, 50)) * np.pi / 2, rng.uniform(-np.pi, np.pi, 1))
    for got, want in zip(from_halfdiff(*angles), ref.from_halfdiff(*angles)):
        assert got.shape == want.shape == (20, 50, 3)
        np.testing.assert_allclose(got, want, rtol=0, atol=8 * np.finfo(float).eps)
    phi = rng.uniform(-np.pi, np.pi, (7, 11))
    assert np.array_equal(fold_phi_d(phi), ref.fold_phi_d(phi))
    for got, want in zip(half_diff_vectors(angles[0], angles[2], angles[3]),
                         ref.half_diff_vectors(angles[0], angles[2], angles[3])):
        np.testing.assert_allclose(got, want, rtol=0, atol=2 * np.finfo(float).eps)


def test_round_trip_both_ways():
    rng = np.random.default_rng(1)
    wi, wo = _hemi(rng, 4000), _hemi(rng, 4000)
    wi2, wo2 = from_halfdiff(*to_halfdiff(wi, wo))
    assert np.allclose(wi2, wi, atol=1e-12) and np.allclose(wo2, wo, atol=1e-12)
    angles = (rng.random(1000) * np.pi / 2, rng.uniform(-np.pi, np.pi, 1000),
              rng.random(1000) * np.pi / 2, rng.uniform(-np.pi, np.pi, 1000))
    back = to_halfdiff(*from_halfdiff(*angles))
    for a, b in zip(angles, back):
        assert np.allclose(a, b, atol=1e-10)


def test_reciprocity_shifts_phi_d_by_pi():
    rng = np.random.default_rng(2)
    wi, wo = _hemi(rng, 2000), _hemi(rng, 2000)
    a = to_halfdiff(wi, wo)
    b = to_halfdiff(wo, wi)
    assert np.allclose(a[0], b[0]) and np.allclose(a[2], b[2])
    assert np.allclose(fold_phi_d(a[3]), fold_phi_d(b[3]), atol=1e-9) or np.allclose(
        np.cos(2 * a[3]), np.cos(2 * b[3]), atol=1e-9)
    assert np.allclose(np.cos(a[3] - b[3]), -1.0, atol=1e-9)


@pytest.mark.parametrize("theta_h", [1e-12, 1e-9, 1e-7, 1e-5, 1.9e-4])
def test_tiny_theta_h_is_resolved(theta_h):
    # the first MERL bin spans theta_h < 1.9e-4 rad; acos(h_z) cannot resolve this
    wi, wo = from_halfdiff(np.full(3, theta_h), np.array([0.0, 1.0, -2.0]),
                           np.array([0.3, 0.8, 1.2]), np.array([0.1, 2.0, -1.0]))
    th, _, td, _ = to_halfdiff(wi, wo)
    # absolute error at the level of the rounding of wi and wo themselves
    assert np.allclose(th, theta_h, rtol=1e-6, atol=1e-15)
    assert np.allclose(td, [0.3, 0.8, 1.2], atol=1e-12)


def test_theta_d_zero_and_opposite_directions():
    w = np.array([[0.3, -0.2, 0.9], [0.0, 0.0, 1.0]])
    w /= np.linalg.norm(w, axis=1)[:, None]
    th, ph, td, pd = to_halfdiff(w, w)  # wi = wo: h = wi, theta_d = 0
    assert np.allclose(th, np.arccos(w[:, 2])) and np.all(td == 0) and np.all(pd == 0)
    with np.errstate(all="raise"):
        th, ph, td, pd = to_halfdiff(w, -w)  # h undefined: taken as the normal
    assert np.all(th == 0) and np.all(np.isfinite(td)) and np.allclose(td, np.arccos(w[:, 2]))


def test_no_warnings_and_shapes():
    with np.errstate(all="raise"):
        out = to_halfdiff(np.zeros((4, 3)) + [0, 0, 1], np.zeros((4, 3)) + [0, 0, 1])
    assert all(o.shape == (4,) for o in out)
    assert np.all(fold_phi_d(np.array([-np.pi, -1e-300, 0.0, np.pi, 3.0])) < np.pi)
    assert np.all(fold_phi_d(np.array([-np.pi, -1e-300, 0.0, np.pi, 3.0])) >= 0)
    h, d = half_diff_vectors(np.array([0.2]), np.array([0.3]), np.array([0.4]))
    assert np.allclose(h, [[np.sin(0.2), 0, np.cos(0.2)]])
    assert np.allclose(d, [[np.sin(0.3) * np.cos(0.4), np.sin(0.3) * np.sin(0.4), np.cos(0.3)]])


def test_table_kernel_angles_agree_with_to_halfdiff():
    """Both forms of the table kernels' conversion (tabulate.kernels._halfdiff: MERL's
    exact one, and the shorter one of the linear lookup) against the numpy reference, on random
    pairs and on the special ones: h along the normal (phi_h undefined), wi = wo
    (theta_d = 0), grazing, and nearly opposite azimuths."""
    from brdf.tabulate.tables.lookup import _halfdiff

    rng = np.random.default_rng(12)
    z = rng.uniform(1e-6, 1.0, (2000, 2))
    phi = rng.uniform(-np.pi, np.pi, (2000, 2))
    r = np.sqrt(1.0 - z * z)
    wi = np.stack([r[:, 0] * np.cos(phi[:, 0]), r[:, 0] * np.sin(phi[:, 0]), z[:, 0]], axis=1)
    wo = np.stack([r[:, 1] * np.cos(phi[:, 1]), r[:, 1] * np.sin(phi[:, 1]), z[:, 1]], axis=1)
    s60, c60 = np.sin(np.radians(60.0)), np.cos(np.radians(60.0))
    special = [([s60, 0.0, c60], [-s60, 0.0, c60]),          # mirror pair: h = n
               ([0.0, 0.0, 1.0], [0.0, 0.0, 1.0]),
               ([0.3, -0.4, np.sqrt(0.75)], [0.3, -0.4, np.sqrt(0.75)]),  # wi = wo
               ([1.0 - 1e-12, 0.0, np.sqrt(2e-12)], [0.0, 1.0 - 1e-12, np.sqrt(2e-12)]),
               ([0.6, 1e-9, 0.8], [-0.6, 1e-9, 0.8])]
    wi = np.concatenate([wi, [a for a, _ in special]])
    wo = np.concatenate([wo, [b for _, b in special]])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    th, _, td, pd = ref.to_halfdiff(wi, wo)
    for exact, tol in ((True, 1e-12), (False, 1e-10)):
        got = np.array([_halfdiff(*a, *b, exact) for a, b in zip(wi, wo)])
        np.testing.assert_allclose(got[:, 0], th, rtol=0, atol=tol)
        np.testing.assert_allclose(got[:, 1], td, rtol=0, atol=tol)
        well_defined = td > 1e-6  # phi_d of wi = h is arbitrary
        dphi = np.angle(np.exp(1j * (got[:, 2] - pd)))[well_defined]
        assert np.abs(dphi).max() < tol, np.abs(dphi).max()

import numpy as np
import pytest
from scipy.interpolate import BSpline, make_lsq_spline

from smartbsp import bspline


def test_basis_matrix_matches_scipy_bspline():
    rng = np.random.default_rng(0)
    u = np.linspace(0, 3, 301)
    for _ in range(20):
        ctrl = rng.normal(size=(6, 2))
        ref = BSpline(bspline.KNOTS, ctrl, 3)
        for d in range(3):
            ours = bspline.basis_matrix(u, derivative=d) @ ctrl
            np.testing.assert_allclose(ours, ref(u, nu=d), atol=1e-12, rtol=0)


def test_partition_of_unity_and_clamped_ends():
    u = np.linspace(0, 3, 1001)
    b = bspline.basis_matrix(u)
    np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-14)
    assert (b >= -1e-15).all()
    ctrl = np.random.default_rng(1).normal(size=(6, 2))
    pts = bspline.evaluate(ctrl, b)
    np.testing.assert_allclose(pts[0], ctrl[0], atol=1e-14)
    np.testing.assert_allclose(pts[-1], ctrl[-1], atol=1e-14)


def test_vectorised_over_many_paths():
    ctrl = np.random.default_rng(2).normal(size=(7, 3, 6, 2))
    pts, kappa, speed = bspline.sample(ctrl, 51)
    assert pts.shape == (7, 3, 51, 2) and kappa.shape == (7, 3, 51) and speed.shape == (7, 3, 51)
    single, k1, _ = bspline.sample(ctrl[4, 2], 51)
    np.testing.assert_allclose(pts[4, 2], single)
    np.testing.assert_allclose(kappa[4, 2], k1)


@pytest.mark.parametrize("radius", [0.25, 1.0, 4.0])
def test_circle_has_curvature_one_over_r(radius):
    t = np.linspace(0, 2 * np.pi, 50)
    d1 = np.stack([-radius * np.sin(t), radius * np.cos(t)], -1)
    d2 = np.stack([-radius * np.cos(t), -radius * np.sin(t)], -1)
    np.testing.assert_allclose(bspline.curvature_from_derivatives(d1, d2), 1 / radius, rtol=1e-12)
    # clockwise: negative
    np.testing.assert_allclose(bspline.curvature_from_derivatives(d1 * [1, -1], d2 * [1, -1]), -1 / radius)
    # and through our basis matrices on a dense cubic spline fitted to a circular arc
    s = np.linspace(0, np.pi, 2000)
    x = np.stack([radius * np.cos(s), radius * np.sin(s)], -1)
    knots = np.r_[[0.0] * 4, np.linspace(0, np.pi, 101)[1:-1], [np.pi] * 4]
    ctrl = make_lsq_spline(s, x, knots, k=3).c
    uu = np.linspace(0.2, np.pi - 0.2, 100)
    d1 = bspline.basis_matrix(uu, knots, 3, 1) @ ctrl
    d2 = bspline.basis_matrix(uu, knots, 3, 2) @ ctrl
    np.testing.assert_allclose(bspline.curvature_from_derivatives(d1, d2), 1 / radius, rtol=1e-4)


def test_line_has_zero_curvature():
    ctrl = np.stack([np.linspace(0, 2.75, 6), 0.3 * np.linspace(0, 2.75, 6) + 0.1], -1)
    _, kappa, _ = bspline.sample(ctrl, 101)
    np.testing.assert_allclose(kappa, 0.0, atol=1e-12)


@pytest.mark.parametrize("n_control", [6, 8])
def test_points_are_the_samples_of_the_spline_scipy_evaluates(n_control):
    """`points` (a cycle's path samples, no derivatives) against scipy's BSpline on the same knots,
    and equal to `sample`'s points to the bit."""
    ctrl = np.random.default_rng(n_control).normal(size=(3, n_control, 2))
    knots = bspline.clamped_knots(n_control)
    u = np.linspace(knots[0], knots[-1], 57)
    got = bspline.points(ctrl, 57)
    for path, c in zip(got, ctrl):
        np.testing.assert_allclose(path, BSpline(knots, c, 3)(u), atol=1e-12)
    np.testing.assert_array_equal(got, bspline.sample(ctrl, 57)[0])

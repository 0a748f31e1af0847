"""Frames: rigid transforms against cases computed by hand, and their inverses."""
import math

import numpy as np
import pytest

from smartbsp.frames import compose, finite_rows, to_child, to_parent, within, wrap_angle


def test_quarter_turn_by_hand():
    # a frame at (2, 3) facing +y: its x axis is the parent's +y, its y axis the parent's -x
    pose = (2.0, 3.0, math.pi / 2)
    np.testing.assert_allclose(to_parent([[1.0, 0.0], [0.0, 1.0]], pose), [[2.0, 4.0], [1.0, 3.0]], atol=1e-12)
    np.testing.assert_allclose(to_child([[2.0, 4.0], [1.0, 3.0]], pose), [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)


def test_inverse_and_composition():
    rng = np.random.default_rng(0)
    a, b = (1.0, -2.0, 0.7), (0.3, 0.5, -2.1)
    pts = rng.normal(size=(10, 2))
    np.testing.assert_allclose(to_child(to_parent(pts, a), a), pts, atol=1e-12)
    # points of frame b (given in a) into a's parent: through a, or at once through compose(a, b)
    np.testing.assert_allclose(to_parent(to_parent(pts, b), a), to_parent(pts, compose(a, b)), atol=1e-12)
    assert compose(a, b)[2] == pytest.approx(0.7 - 2.1)


@pytest.mark.parametrize("angle, wrapped", [(0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi),
                                            (3 * math.pi / 2, -math.pi / 2), (-7.0, -7.0 + 2 * math.pi)])
def test_wrap_angle(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped)
    np.testing.assert_allclose(wrap_angle(np.array([angle])), [wrapped])


def test_finite_rows_and_within_against_a_loop():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2.0, 2.0, (500, 2))
    pts[rng.random(500) < 0.1, 0] = np.nan
    pts[rng.random(500) < 0.05, 1] = np.inf
    pts[7] = (1.0, 0.0)  # exactly on the circle below: kept
    finite = finite_rows(pts)
    expected = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1])]
    np.testing.assert_array_equal(finite, np.array(expected))
    near = within(finite, (0.5, 0.0), 0.5)
    expected = [p for p in finite if (p[0] - 0.5) ** 2 + p[1] ** 2 <= 0.25]
    np.testing.assert_array_equal(near, np.array(expected))
    assert [1.0, 0.0] in near.tolist()
    assert finite_rows(np.empty((0, 2))).shape == within(np.empty((0, 2)), (0, 0), 1.0).shape == (0, 2)

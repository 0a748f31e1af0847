import numpy as np
import pytest

from smartbsp.datasets import make_grids


def test_authors_distribution():
    g = make_grids("authors", 2000, seed=1)
    assert g.shape == (2000, 5, 5) and g.dtype == np.float32
    occupied = g == 0
    assert (occupied[:, :, :2].sum(axis=(1, 2)) == 0).all()
    assert (occupied[:, :, 2:].sum(axis=1) == 1).all()  # exactly one occupied row per column 2..4
    rows = np.argmax(occupied[:, :, 4], axis=1)
    assert np.bincount(rows, minlength=5).min() > 300  # all rows used


def test_seeded_and_distinct():
    np.testing.assert_array_equal(make_grids("mixed", 100, 4), make_grids("mixed", 100, 4))
    assert not np.array_equal(make_grids("mixed", 100, 4), make_grids("mixed", 100, 5))


def test_density_rate():
    g = make_grids("density:0.2", 5000, seed=2)
    assert abs((g == 0).mean() - 0.2) < 0.005
    assert (make_grids("density:0", 10, 0) == 1).all() and (make_grids("density:1", 10, 0) == 0).all()


def test_mixed_has_near_ring_obstacles():
    g = make_grids("mixed", 5000, seed=3)
    assert (g[:, :, :2] == 0).any(axis=(1, 2)).mean() > 0.2
    assert set(np.unique(g)) <= {0.0, 1.0}


@pytest.mark.parametrize("name", ["nope", "density:x", "density:1.5"])
def test_bad_names(name):
    with pytest.raises(ValueError, match="dataset|density"):
        make_grids(name, 5, 0)

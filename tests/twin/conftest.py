import numpy as np
import pytest

pybullet = pytest.importorskip("pybullet")


@pytest.fixture
def client():
    """A fresh headless PyBullet client per test (no module-global state)."""
    from pybullet_utils.bullet_client import BulletClient

    c = BulletClient(connection_mode=pybullet.DIRECT)
    c.setGravity(0, 0, -9.81)
    c.setTimeStep(1.0 / 250.0)
    yield c
    c.disconnect()


@pytest.fixture
def rng():
    return np.random.default_rng(1234)

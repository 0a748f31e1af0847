import numpy as np
import pytest

pybullet = pytest.importorskip("pybullet")


@pytest.fixture
def client():
    """A fresh headless PyBullet client per test (no module-global state)."""
    from pybullet_utils.bullet_client import BulletClient

    from twin.sim import TwinConfig, configure_client

    c = BulletClient(connection_mode=pybullet.DIRECT)
    configure_client(c, TwinConfig())  # the twin's own engine settings (250 Hz, solver)
    yield c
    c.disconnect()


@pytest.fixture
def rng():
    return np.random.default_rng(1234)

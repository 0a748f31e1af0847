"""PyBullet digital twin of the JetRacer (needs pybullet: the `twin` extra)."""

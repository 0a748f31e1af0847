"""Seeded grid datasets (float32 [N, S, R], 1 free, 0 occupied; the paper's 5 x 5 by default).

- `authors`: the published training distribution: all free, then one random occupied row in
  each of columns 2, 3 and 4 (2..R-1 on a grid of R rings). Every such 5 x 5 grid has a
  collision-free path.
- `density:P`: each cell occupied independently with probability P.
- `mixed`: a blend that also puts obstacles in the two near rings, for robustness:
  40% `authors`; 30% `authors` plus, in each of columns 0 and 1 independently with probability
  0.5, one random occupied row that is not the centre row of column 0 (row S // 2, which A1-A2
  always crosses, so it would leave no free path at all); 30% `density:P` with P uniform in
  [0.05, 0.3].
"""
import numpy as np

from .grid import GridSpec

DATASETS = ("authors", "mixed", "density:P")


def _authors(rng: np.random.Generator, n: int, shape) -> np.ndarray:
    grids = np.ones((n,) + shape, dtype=np.float32)
    rows = np.arange(n)
    for col in range(2, shape[1]):
        grids[rows, rng.integers(0, shape[0], n), col] = 0.0
    return grids


def _density(rng: np.random.Generator, n: int, p, shape) -> np.ndarray:
    p = np.broadcast_to(np.asarray(p, dtype=np.float64), (n,))[:, None, None]
    return np.where(rng.random((n,) + shape) < p, 0.0, 1.0).astype(np.float32)


def _mixed(rng: np.random.Generator, n: int, shape) -> np.ndarray:
    kind = rng.choice(3, size=n, p=[0.4, 0.3, 0.3])
    grids = _authors(rng, n, shape)
    rows = np.arange(n)
    sectors = shape[0]
    for col, choices in ((0, np.delete(np.arange(sectors), sectors // 2)), (1, np.arange(sectors))):
        put = (kind == 1) & (rng.random(n) < 0.5)
        pick = choices[rng.integers(0, len(choices), n)]
        grids[rows[put], pick[put], col] = 0.0
    dense = _density(rng, n, rng.uniform(0.05, 0.3, n), shape)
    grids[kind == 2] = dense[kind == 2]
    return grids


def make_grids(name: str, n: int, seed: int, spec: GridSpec = GridSpec()) -> np.ndarray:
    """`n` grids [n, S, R] of dataset `name` ("authors", "mixed" or "density:P") for the sectors and
    rings of `spec`, reproducible from `seed`."""
    if n < 0:
        raise ValueError(f"number of grids must be >= 0, got {n}")
    rng = np.random.default_rng(seed)
    shape = spec.shape
    if name == "authors":
        return _authors(rng, n, shape)
    if name == "mixed":
        return _mixed(rng, n, shape)
    if name.startswith("density:"):
        try:
            p = float(name.split(":", 1)[1])
        except ValueError:
            p = float("nan")
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"dataset {name!r}: density must be a number in [0, 1]")
        return _density(rng, n, p, shape)
    raise ValueError(f"unknown dataset {name!r}; choose from {', '.join(DATASETS)}")

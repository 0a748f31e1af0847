"""Grid-level evaluation of a planner against the exact optimum (the paper's Table 2 metric).

A planner here is a function from grids [N, 5, 5] to path indices [5 actors, N] (one path per
normalized target). Success is the paper's definition: the chosen path has no sample inside an
occupied cell.
"""
import time
from typing import Callable

import numpy as np

from .grid import SECTORS
from .paths import PathSet, choice_index, probs_to_choices

GridPlanner = Callable[[np.ndarray], np.ndarray]


def exact_planner(paths: PathSet) -> GridPlanner:
    return lambda grids: np.stack([paths.optimal(grids, k).index for k in range(SECTORS)])


def actor_planner(probs_fn: Callable[[np.ndarray], np.ndarray]) -> GridPlanner:
    """Argmax paths of actors given `probs_fn(grids [N,5,5]) -> probs [N, 5 actors, 5, 5]`."""
    return lambda grids: choice_index(probs_to_choices(probs_fn(grids))).T


def evaluate(planner: GridPlanner, grids: np.ndarray, paths: PathSet, batch: int = 4096) -> dict:
    """Per-actor success rates and cost gap to the exact optimum; time per grid for the planner."""
    n = len(grids)
    chosen = np.empty((SECTORS, n), dtype=np.int64)
    elapsed = 0.0
    for start in range(0, n, batch):
        part = grids[start:start + batch]
        t0 = time.perf_counter()
        chosen[:, start:start + batch] = planner(part)
        elapsed += time.perf_counter() - t0
    feasible = ~paths.collisions(grids).all(axis=1)
    actors = []
    for k in range(SECTORS):
        cost, collides = paths.cost_of(grids, chosen[k], k)
        best = paths.optimal(grids, k).cost
        success = ~collides
        actors.append({
            "target_sector": k,
            "success_rate": float(success.mean()) if n else float("nan"),
            "success_rate_feasible": float(success[feasible].mean()) if feasible.any() else float("nan"),
            "mean_cost": float(cost.mean()) if n else float("nan"),
            "mean_optimal_cost": float(best.mean()) if n else float("nan"),
            "mean_cost_gap": float((cost - best).mean()) if n else float("nan"),
            "optimal_rate": float(np.isclose(cost, best).mean()) if n else float("nan"),
        })
    return {
        "grids": n,
        "feasible_fraction": float(feasible.mean()) if n else float("nan"),
        "mean_success_rate": float(np.mean([a["success_rate"] for a in actors])),
        "time_per_grid_us": 1e6 * elapsed / max(n, 1),
        "actors": actors,
    }

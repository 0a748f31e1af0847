"""Grid-level evaluation of a planner against the exact optimum (the paper's Table 2 metric).

A planner here is a function from grids [N, S, R] to the rows of one path per normalized target,
[S actors, N, R-1]. Success is the paper's definition: the chosen path has no sample inside an
occupied cell. `paths` is the grid's smartbsp.paths.PathSet or smartbsp.spans.SpanPaths
(`smartbsp.spans.paths_for`): the optimum is the same.
"""
import time
from typing import Callable

import numpy as np

from .paths import probs_to_choices

GridPlanner = Callable[[np.ndarray], np.ndarray]


def exact_planner(paths) -> GridPlanner:
    targets = range(paths.spec.sectors)
    return lambda grids: np.stack([best.choices for best in paths.optimal_all(grids, targets)])


def actor_planner(probs_fn: Callable[[np.ndarray], np.ndarray]) -> GridPlanner:
    """Argmax paths of actors given `probs_fn(grids [N,S,R]) -> probs [N, S actors, S, R]`."""
    return lambda grids: np.moveaxis(probs_to_choices(probs_fn(grids)), 1, 0)


def evaluate(planner: GridPlanner, grids: np.ndarray, paths, batch: int = 4096) -> dict:
    """Per-actor success rates and cost gap to the exact optimum; time per grid for the planner."""
    n = len(grids)
    sectors = paths.spec.sectors
    chosen = np.empty((sectors, n, paths.spec.rings - 1), dtype=np.int64)
    elapsed = 0.0
    for start in range(0, n, batch):
        part = grids[start:start + batch]
        t0 = time.perf_counter()
        chosen[:, start:start + batch] = planner(part)
        elapsed += time.perf_counter() - t0
    parts = range(0, n, batch)
    feasible = np.concatenate([paths.feasible(grids[i:i + batch]) for i in parts]) if n else np.zeros(0, bool)
    optimum = [paths.optimal_all(grids[i:i + batch], range(sectors)) for i in parts]
    actors = []
    for k in range(sectors):
        cost, collides = paths.cost_of_choices(grids, chosen[k], k)
        best = np.concatenate([part[k].cost for part in optimum]) if n else np.zeros(0)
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

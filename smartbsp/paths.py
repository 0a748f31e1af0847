"""The candidate paths of a grid geometry, their costs, and the exact planner by enumeration.

A path is fixed by one sector row per ring 1..N-1 (the actor's columns 1..N-1); with S rows that is
S^(N-1) paths, 5^4 = 625 on the paper's grid. Their shapes, distances and curvatures do not depend
on the grid, so a PathSet computes them once; what a grid changes is only which paths collide,
which is one boolean matrix product between the grid's occupied cells and each path's [P, S * N]
cell footprint. That is only possible while S^(N-1) is small (`MAX_ENUMERATED`); finer grids use
smartbsp.spans, the same costs by dynamic programming over the B-spline's spans.
"""
import math
from dataclasses import dataclass

import numpy as np

from . import bspline
from .cost import CostWeights, discrete_curvature_sum, end_distance, squared_curvature_integral
from .grid import GridSpec, cell_of_points, cells_within

N_PATHS = 5 ** 4  # 625 on the paper's 5 x 5 grid
MAX_ENUMERATED = 20000  # paths a PathSet holds at most (8^4 = 4096, 7^5 = 16807; 9^8 is 43 million)


def n_paths(spec: GridSpec) -> int:
    """S^(N-1): the number of candidate paths of a grid geometry."""
    return spec.sectors ** (spec.rings - 1)


def default_samples(spec: GridSpec) -> int:
    """Samples along a path: the paper's 101 over its 3 spans, the same density for N - 2 spans."""
    return 1 + math.ceil(100 * (spec.rings - 2) / 3)


def _place(spec: GridSpec) -> np.ndarray:
    return spec.sectors ** np.arange(spec.rings - 2, -1, -1, dtype=np.int64)  # ring 1 most significant


def all_choices(spec: GridSpec = GridSpec()) -> np.ndarray:
    """[S^(N-1), N-1] sector rows for rings 1..N-1; path index = sum(row_j * S^(N-2-j)) (ring 1 most
    significant)."""
    idx = np.arange(n_paths(spec))
    return (idx[:, None] // _place(spec)[None, :]) % spec.sectors


def choice_index(choices: np.ndarray, spec: GridSpec = GridSpec()) -> np.ndarray:
    """Path index of sector rows [..., N-1] (inverse of `all_choices`)."""
    return np.asarray(choices, dtype=np.int64).dot(_place(spec))


def probs_to_choices(probs: np.ndarray) -> np.ndarray:
    """The actor's argmax path: probs [..., S rows, N columns] -> sector rows [..., N-1] for rings 1..N-1.

    Column 0 is not used (A2 is fixed straight ahead). This is the one post-processing step that
    training, the twin and the vehicle runtime share.
    """
    return np.asarray(probs)[..., :, 1:].argmax(axis=-2)


def control_points(choices: np.ndarray, spec: GridSpec) -> np.ndarray:
    """[..., N+1, 2] control points: A1 origin, A2 ring 0 straight ahead, A3..A(N+1) the chosen cells."""
    c = np.asarray(choices, dtype=np.int64)
    theta = spec.sector_centers_rad[c]
    r = spec.ring_centers[1:]
    chosen = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)
    head = np.zeros(c.shape[:-1] + (2, 2))
    head[..., 1, 0] = spec.ring_centers[0]
    return np.concatenate([head, chosen], axis=-2)


def footprint(points: np.ndarray, spec: GridSpec, inflation: float = 0.0) -> np.ndarray:
    """[..., S * N] cells touched by the samples of each path [..., samples, 2] (within `inflation` metres)."""
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 2)
    if inflation > 0.0:
        touched = cells_within(flat, spec, inflation)
    else:
        row, col, inside = cell_of_points(flat, spec)
        touched = np.zeros((flat.shape[0], spec.cells), dtype=bool)
        touched[np.flatnonzero(inside), row * spec.rings + col] = True
    return touched.reshape(pts.shape[:-2] + (pts.shape[-2], spec.cells)).any(axis=-2)


@dataclass(frozen=True)
class PlanChoice:
    """Best paths for a batch of grids: index into the PathSet (-1 from smartbsp.spans), rows [N, N-1],
    cost [N], collides [N]."""

    index: np.ndarray
    choices: np.ndarray
    cost: np.ndarray
    collides: np.ndarray


class PathSet:
    """All S^(N-1) candidate paths of one grid geometry with their grid-independent cost terms."""

    def __init__(self, spec: GridSpec = GridSpec(), weights: CostWeights = CostWeights(),
                 samples: int = None, inflation: float = 0.0):
        if inflation < 0.0:
            raise ValueError(f"inflation must be >= 0, got {inflation}")
        if n_paths(spec) > MAX_ENUMERATED:
            raise ValueError(f"a {spec.sectors} x {spec.rings} grid has {n_paths(spec)} paths, more than "
                             f"{MAX_ENUMERATED} to enumerate; use smartbsp.spans.SpanPaths")
        self.spec = spec
        self.weights = weights
        self.samples = default_samples(spec) if samples is None else samples
        samples = self.samples
        self.inflation = inflation
        self.choices = all_choices(spec)
        self.control_points = control_points(self.choices, spec)
        self.points, self.curvature, speed = bspline.sample(self.control_points, samples)
        if weights.curvature == "paper":
            u = bspline.sampling_matrices(samples, spec.rings + 1)[0]
            self.curv_cost = squared_curvature_integral(self.curvature, speed, u)
        else:
            self.curv_cost = discrete_curvature_sum(self.points)
        targets = spec.targets()
        self.dist_cost = np.stack([end_distance(self.points, g) for g in targets])  # [S, P]
        self.free_cost = weights.dist * self.dist_cost + weights.curv * self.curv_cost[None, :]
        self.footprint = footprint(self.points, spec, inflation)  # [P, S * N]
        self._footprint_f = self.footprint.astype(np.float32).T  # [S * N, P]

    def collisions(self, grids: np.ndarray) -> np.ndarray:
        """[N, P] whether each path has a sample in an occupied cell of each grid [N, S, N]."""
        occupied = (np.asarray(grids, dtype=np.float32).reshape(-1, self.spec.cells) < 0.5).astype(np.float32)
        return occupied @ self._footprint_f > 0.5

    def feasible(self, grids: np.ndarray) -> np.ndarray:
        """[N] whether each grid has a free path."""
        return ~self.collisions(grids).all(axis=1)

    def costs(self, grids: np.ndarray, target: int) -> np.ndarray:
        """[N, P] total cost of every path on every grid toward normalized target `target`."""
        return self.free_cost[target][None, :] + self.weights.obs * self.collisions(grids)

    def cost_of_choices(self, grids: np.ndarray, choices: np.ndarray, target: int):
        """(cost [N], collides [N]) of the path of sector rows `choices` [N, N-1] on each grid."""
        return self.cost_of(grids, choice_index(choices, self.spec), target)

    def cost_of(self, grids: np.ndarray, index: np.ndarray, target: int):
        """(cost [N], collides [N]) of path `index` [N] on each grid [N, S, N]."""
        grids = np.asarray(grids, dtype=np.float32).reshape(-1, self.spec.cells)
        index = np.asarray(index, dtype=np.int64)
        collides = ((grids < 0.5) & self.footprint[index]).any(axis=1)
        return self.free_cost[target][index] + self.weights.obs * collides, collides

    def optimal(self, grids: np.ndarray, target: int, extra_collisions=None) -> PlanChoice:
        """The exact planner: the least-cost path of all S^(N-1) toward `target` on each grid.

        `extra_collisions` [N, P], optional: paths that collide for another reason (the vehicle
        runtime's check against points too near for the grid)."""
        collides = self.collisions(grids)
        if extra_collisions is not None:
            collides |= extra_collisions
        costs = self.free_cost[target] + self.weights.obs * collides
        index = costs.argmin(axis=1)
        rows = np.arange(costs.shape[0])
        return PlanChoice(index, self.choices[index], costs[rows, index], collides[rows, index])

    def optimal_all(self, grids: np.ndarray, targets) -> list:
        """`optimal` toward each of `targets`."""
        return [self.optimal(grids, k) for k in targets]

    # the vehicle runtime's view (shared with smartbsp.spans.SpanPaths): paths named by their rows
    def on_every_path(self) -> np.ndarray:
        """[cells] the cells every path touches."""
        return self.footprint.all(axis=0)

    def footprint_of(self, choices: np.ndarray) -> np.ndarray:
        """[..., cells] the cells the paths of rows `choices` [..., N-1] touch."""
        return self.footprint[choice_index(choices, self.spec)]

    def curv_cost_of(self, choices: np.ndarray) -> np.ndarray:
        return self.curv_cost[choice_index(choices, self.spec)]

    def free_cost_of(self, choices: np.ndarray, target: int) -> np.ndarray:
        return self.free_cost[target][choice_index(choices, self.spec)]

    def dist_cost_of(self, choices: np.ndarray, target: int) -> np.ndarray:
        return self.dist_cost[target][choice_index(choices, self.spec)]

    def path(self, choices: np.ndarray):
        """(control points [N+1, 2], samples [samples, 2]) of the path of rows `choices` [N-1]."""
        index = int(choice_index(choices, self.spec))
        return self.control_points[index], self.points[index]

    def points_of(self, choices: np.ndarray) -> np.ndarray:
        """[..., samples, 2] the samples of the paths of rows `choices` [..., N-1]."""
        return self.points[choice_index(choices, self.spec)]

    def unit_points(self) -> np.ndarray:
        """[units, k, 2] the samples of the units a per-unit collision mask (`extra_collisions` of
        `optimal`) speaks of: here the paths."""
        return self.points

    def unit_hits_of(self, hits: np.ndarray, choices: np.ndarray) -> np.ndarray:
        """[...] whether the paths of rows `choices` contain a unit marked in `hits` [units]."""
        return hits[choice_index(choices, self.spec)]

    def extra_from_hits(self, hits: np.ndarray):
        """`optimal`'s extra_collisions for one grid from a per-unit mask [units]."""
        return hits[None]

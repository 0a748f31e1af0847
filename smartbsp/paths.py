"""The candidate paths of a grid geometry, their costs, and the exact planner by enumeration.

A path is fixed by one sector row per ring 1..N-1 (the actor's columns 1..N-1); with S rows that is
S^(N-1) paths, 5^4 = 625 on the paper's grid. Their shapes, distances and curvatures do not depend
on the grid, so a PathSet computes them once; what a grid changes is only which paths collide,
which is one boolean matrix product between the grid's occupied cells and each path's [P, S * N]
cell footprint. That is only possible while S^(N-1) is small (`MAX_ENUMERATED`); finer grids use
smartbsp.spans, the same costs by dynamic programming over the B-spline's spans.
"""
import functools
import math
from dataclasses import dataclass

import numpy as np

from . import bspline
from .cost import CostWeights, discrete_curvature_sum, end_distance, squared_curvature_integral
from .grid import GridSpec, cell_of_points, cells_within, polar, polar_slots

N_PATHS = 5 ** 4  # 625 on the paper's 5 x 5 grid
MAX_ENUMERATED = 20000  # paths a PathSet holds at most (8^4 = 4096, 7^5 = 16807; 9^8 is 43 million)


def n_paths(spec: GridSpec) -> int:
    """S^(N-1): the number of candidate paths of a grid geometry."""
    return spec.sectors ** (spec.rings - 1)


def default_samples(spec: GridSpec) -> int:
    """Samples along a path: the paper's 101 over its 3 spans, the same density for N - 2 spans."""
    return 1 + math.ceil(100 * (spec.rings - 2) / 3)


def _place(spec: GridSpec) -> np.ndarray:
    return _place_values(spec.sectors, spec.rings)


@functools.lru_cache(maxsize=16)
def _place_values(sectors: int, rings: int) -> np.ndarray:
    """Place values of the rows of rings 1..N-1, ring 1 most significant (cached: every planning
    cycle names its paths by their rows several times)."""
    place = sectors ** np.arange(rings - 2, -1, -1, dtype=np.int64)
    place.setflags(write=False)
    return place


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


FOOTPRINT_STEPS = 333  # dense parameter steps per B-spline span before corner crossings are bisected
_BISECTIONS = 40  # halvings of a parameter step of 3e-3: below 1e-14, the limit of float64
_FOOTPRINT_CHUNK = 1024  # paths at a time (bounds the dense samples' memory on finer grids)


def curve_footprint(control_points: np.ndarray, spec: GridSpec, span: int = None) -> np.ndarray:
    """[P, S * N] cells the continuous B-spline of each path [P, N + 1, 2] passes through (on span
    `span` only, u in [span, span + 1], if given), not only its sampled points.

    The curve is sampled densely; where two consecutive samples lie in cells that do not share an
    edge (a cell corner between them, or a cell skipped), the parameter step is halved until every
    step joins neighbouring cells, and every sample on the way marks its cell. What this can miss:
    a dip into a cell and back out between two dense samples (about 4 mm apart on the paper's
    grid), shallower than that step's sagitta (under 10 micrometres on these paths). The samples
    of a span are those of the whole path on it, so the spans' footprints add up to the path's."""
    cp = np.asarray(control_points, dtype=np.float64)
    if len(cp) > _FOOTPRINT_CHUNK:
        return np.concatenate([curve_footprint(cp[k:k + _FOOTPRINT_CHUNK], spec, span)
                               for k in range(0, len(cp), _FOOTPRINT_CHUNK)])
    knots = bspline.clamped_knots(cp.shape[-2])
    if span is None:
        u = np.arange(FOOTPRINT_STEPS * int(knots[-1]) + 1) / FOOTPRINT_STEPS
    else:
        u = (FOOTPRINT_STEPS * span + np.arange(FOOTPRINT_STEPS + 1)) / FOOTPRINT_STEPS
    pts = np.matmul(bspline.basis_matrix(u, knots), cp)  # [P, S, 2] (matmul: einsum is slower here)
    touched = footprint(pts, spec)
    a, r = _slots(pts.reshape(-1, 2), spec)
    a, r = a.reshape(pts.shape[:2]), r.reshape(pts.shape[:2])
    path, i = np.nonzero(np.abs(np.diff(a, axis=1)) + np.abs(np.diff(r, axis=1)) > 1)
    u0, u1 = u[i], u[i + 1]
    s0, s1 = (a[path, i], r[path, i]), (a[path, i + 1], r[path, i + 1])
    for _ in range(_BISECTIONS):
        if len(path) == 0:
            break
        mid = 0.5 * (u0 + u1)
        m = np.einsum("kj,kjd->kd", bspline.basis_matrix(mid, knots), cp[path])
        row, col, inside = cell_of_points(m, spec)
        touched[path[inside], row * spec.rings + col] = True
        ma, mr = _slots(m, spec)
        # keep the halves whose ends are still not neighbours
        left = np.abs(ma - s0[0]) + np.abs(mr - s0[1]) > 1
        right = np.abs(s1[0] - ma) + np.abs(s1[1] - mr) > 1
        path = np.concatenate([path[left], path[right]])
        u0, u1 = np.concatenate([u0[left], mid[right]]), np.concatenate([mid[left], u1[right]])
        s0 = (np.concatenate([s0[0][left], ma[right]]), np.concatenate([s0[1][left], mr[right]]))
        s1 = (np.concatenate([ma[left], s1[0][right]]), np.concatenate([mr[left], s1[1][right]]))
    return touched


def _slots(points: np.ndarray, spec: GridSpec):
    r, theta = polar(points)
    return polar_slots(r, theta, spec)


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
        # the cells the continuous curve passes through; inflated, the cells near its samples (an
        # inflation wider than the samples' spacing covers the curve between them)
        self.footprint = (footprint(self.points, spec, inflation) if inflation > 0.0
                          else curve_footprint(self.control_points, spec))  # [P, S * N]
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
        return self.best(collides, target)

    def best(self, collides: np.ndarray, target: int) -> PlanChoice:
        """The least-cost path toward `target` given which paths collide [N, 625] (from the cells,
        or from the scan's points on the vehicle, smartbsp.swept)."""
        collides = np.asarray(collides, dtype=bool)
        costs = self.free_cost[target] + self.weights.obs * collides
        index = costs.argmin(axis=1)
        rows = np.arange(costs.shape[0])
        return PlanChoice(index, self.choices[index], costs[rows, index], collides[rows, index])

    def optimal_all(self, grids: np.ndarray, targets, extra_collisions=None) -> list:
        """`optimal` toward each of `targets` (the collisions found once)."""
        collides = self.collisions(grids)
        if extra_collisions is not None:
            collides |= extra_collisions
        return [self.best(collides, k) for k in targets]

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

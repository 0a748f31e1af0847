"""The exact planner for any grid size, by dynamic programming over the B-spline's spans.

A path on a grid of N rings has N + 1 control points (A1 and A2 fixed, then one chosen sector row
c_m per ring m + 1, m = 0..N-2) and N - 2 spans; on span j (u in [j, j + 1]) only control points
j..j+3 have non-zero basis functions, i.e. the rows c_(j-2)..c_(j+1) (those that exist). Every
term of the cost is a sum over samples, and each sample lies in one span, so

    cost = sum_j curv_j(c_lo(j)..c_(j+1)) + dist_k(c_(N-2)) + obs * OR_j collides_j(c_lo(j)..c_(j+1))

with lo(j) = max(j - 2, 0): a chain of pieces that each depend on at most four consecutive rows.
Dynamic programming over the rows with the last three as state finds the optimum in
(N - 2) * S^4 steps instead of enumerating S^(N-1) paths (9 x 9: 46 thousand against 43 million).
The collision term is an OR, not a sum, so the optimum is the better of two programmes: the
least-cost path through free pieces only, and the least-cost path ignoring collisions plus `obs`
(which is grid-independent and computed once). Tests check the result against the enumeration of
smartbsp.paths on every size small enough to enumerate.

Samples are those of smartbsp.paths (evenly spaced in u, `default_samples`), and a piece's cells
are those its span of the continuous curve passes through (`curve_footprint`), so the pieces add up
to the PathSet's own numbers: the trapezoid rule of the `paper` curvature term is a weighted sum of
per-sample values, each owned by its span. The `authors` term (a discrete curvature over sample
triples) couples five control points where a triple straddles two spans; that still fits the
programme's state on grids of up to 5 rings, and is refused beyond.
"""
import functools

import numpy as np

from . import bspline
from .cost import CostWeights, discrete_curvature_sum
from .grid import GridSpec
from .paths import (
    MAX_ENUMERATED,
    PathSet,
    PlanChoice,
    control_points,
    curve_footprint,
    default_samples,
    footprint,
    n_paths,
)

STATE = 3  # rows the programme carries: a piece depends on at most STATE + 1 consecutive rows
_CHUNK = 512  # entries whose footprint is computed at once


class Piece:
    """The cost terms of one span for every combination of its rows c_lo..c_hi (ring lo + 1 most
    significant): curvature [E], cell footprint [E, cells], and the span's sample points [E, k, 2]."""

    def __init__(self, lo: int, hi: int, curv: np.ndarray, cells: np.ndarray, points: np.ndarray):
        self.lo, self.hi = lo, hi
        self.curv = curv
        self.footprint = cells
        self.points = points

    @property
    def width(self) -> int:
        return self.hi - self.lo + 1

    def entry(self, choices: np.ndarray, sectors: int) -> np.ndarray:
        """[...] the entry of the rows [..., N-1] of whole paths in this piece's tables."""
        place = sectors ** np.arange(self.width - 1, -1, -1, dtype=np.int64)
        return np.asarray(choices, dtype=np.int64)[..., self.lo:self.hi + 1].dot(place)


def _windows(sectors: int, width: int) -> np.ndarray:
    """[S^w, w] every combination of w rows, the first most significant."""
    idx = np.arange(sectors ** width)
    place = sectors ** np.arange(width - 1, -1, -1)
    return (idx[:, None] // place[None, :]) % sectors


class SpanPaths:
    """Every path of one grid geometry as a chain of per-span pieces, and the exact planner by DP.

    The interface follows smartbsp.paths.PathSet where paths are named by their rows (`choices`,
    [N, N-1]) rather than by an index into an enumeration."""

    def __init__(self, spec: GridSpec = GridSpec(), weights: CostWeights = CostWeights(),
                 samples: int = None, inflation: float = 0.0):
        if inflation < 0.0:
            raise ValueError(f"inflation must be >= 0, got {inflation}")
        self.spec, self.weights, self.inflation = spec, weights, inflation
        self.samples = default_samples(spec) if samples is None else samples
        sectors, rings = spec.shape
        self.n_choices = rings - 1
        n_control = rings + 1
        spans = n_control - bspline.DEGREE
        u, b0, b1, b2 = bspline.sampling_matrices(self.samples, n_control)
        span_of = np.minimum(np.floor(u).astype(np.int64), spans - 1)
        du = np.diff(u)
        trapezoid = 0.5 * (np.append(du, 0.0) + np.insert(du, 0, 0.0))  # per-sample weights of the rule
        self.pieces = []
        for j in range(spans):
            lo, hi = max(j - 2, 0), j + 1
            rows = np.zeros((sectors ** (hi - lo + 1), self.n_choices), dtype=np.int64)
            rows[:, lo:hi + 1] = _windows(sectors, hi - lo + 1)  # rows outside the window do not count
            ctrl = control_points(rows, spec)
            own = np.flatnonzero(span_of == j)
            first, last = int(own[0]), int(own[-1])
            if weights.curvature == "paper":
                need = own
            else:  # triples centred on max(first - 1, 1)..min(last - 1, samples - 2): their last sample is ours
                need = np.arange(max(first - 2, 0), min(last, self.samples - 1) + 1)
            support = np.flatnonzero(np.abs(np.concatenate([b0[need], b1[need], b2[need]])).sum(axis=0))
            if support.min() < lo + 2 * (lo > 0) or support.max() > hi + 2:
                raise ValueError(f"the {weights.curvature!r} curvature term couples more than {STATE + 1} "
                                 f"rows on a grid of {rings} rings; the dynamic programme cannot score it")
            points = bspline.evaluate(ctrl, b0[need])
            if weights.curvature == "paper":
                d1, d2 = bspline.evaluate(ctrl, b1[own]), bspline.evaluate(ctrl, b2[own])
                speed = np.hypot(d1[..., 0], d1[..., 1])
                curv = (bspline.curvature_from_derivatives(d1, d2) ** 2 * speed) @ trapezoid[own]
            else:
                curv = discrete_curvature_sum(points)
            own_points = bspline.evaluate(ctrl, b0[own])
            if inflation > 0.0:  # as PathSet.footprint, span by span
                cells = np.concatenate([footprint(own_points[i:i + _CHUNK], spec, inflation)  # bounded memory
                                        for i in range(0, len(rows), _CHUNK)])
            else:
                cells = curve_footprint(ctrl, spec, span=j)
            self.pieces.append(Piece(lo, hi, curv, cells, own_points))
        # the end of a clamped spline is its last control point: the centre of the chosen outer cell
        ends = spec.targets()
        self.dist_cost = np.hypot(*(ends[None, :, :] - ends[:, None, :]).transpose(2, 0, 1))  # [target, last row]
        for piece in self.pieces:
            piece.footprint.setflags(write=False)
            piece.cost = weights.curv * piece.curv
        self._footprint_f = [p.footprint.astype(np.float32).T for p in self.pieces]  # [cells, E]
        # all pieces' entries in one vector, and for each cell the entries touching it (CSR): one
        # grid's piece costs are a copy and one assignment of inf
        self._bounds = np.cumsum([0] + [len(p.curv) for p in self.pieces])
        self._cost_all = np.concatenate([p.cost for p in self.pieces])
        cell, entry = np.nonzero(np.concatenate([p.footprint for p in self.pieces]).T)
        self._by_cell = [entry[a:b] for a, b in zip(*(lambda e: (e[:-1], e[1:]))(
            np.searchsorted(cell, np.arange(spec.cells + 1))))]
        free = self._forward([p.cost[None, :] for p in self.pieces])
        # per target, the least-cost path ignoring collisions: the same for every grid
        self._unconstrained = [self._finish(*free, k) for k in range(sectors)]

    # ------------------------------------------------------------------ collisions
    def piece_collisions(self, grids: np.ndarray) -> list:
        """Per piece, [N, E] whether each of its entries has a sample in an occupied cell of each grid."""
        occupied = np.asarray(grids, dtype=np.float32).reshape(-1, self.spec.cells) < 0.5
        return [occupied.astype(np.float32) @ f > 0.5 for f in self._footprint_f]

    def piece_costs(self, grids: np.ndarray, extra_collisions=None) -> list:
        """Per piece, [N, E] its entries' curvature cost on each grid, inf where they collide (and
        where `extra_collisions`, per piece [N, E], says they do)."""
        occupied = np.asarray(grids, dtype=np.float32).reshape(-1, self.spec.cells) < 0.5
        if len(occupied) == 1:
            cost = self._cost_all.copy()
            cells = np.flatnonzero(occupied[0])
            if len(cells):
                cost[np.concatenate([self._by_cell[c] for c in cells])] = np.inf
            pieces = [cost[None, a:b] for a, b in zip(self._bounds[:-1], self._bounds[1:])]
            hits = [None] * len(pieces)
        else:
            hits = self.piece_collisions(grids)
            pieces = [np.where(h, np.inf, p.cost[None, :]) for h, p in zip(hits, self.pieces)]
        if extra_collisions is not None:
            for c, e in zip(pieces, extra_collisions):
                c[np.broadcast_to(e, c.shape)] = np.inf
        return pieces

    def footprint_of(self, choices: np.ndarray) -> np.ndarray:
        """[..., cells] the cells the paths of rows `choices` [..., N-1] touch."""
        s = self.spec.sectors
        return np.logical_or.reduce([p.footprint[p.entry(choices, s)] for p in self.pieces])

    def cost_of_choices(self, grids: np.ndarray, choices: np.ndarray, target: int, extra=None):
        """(cost [N], collides [N]) of the paths of rows `choices` [N, N-1] on each grid [N, S, N];
        `extra`: per piece [N, E] entries that collide for another reason."""
        choices = np.asarray(choices, dtype=np.int64)
        occupied = np.asarray(grids, dtype=np.float32).reshape(-1, self.spec.cells) < 0.5
        collides = (occupied & self.footprint_of(choices)).any(axis=1)
        rows = np.arange(len(choices))
        if extra is not None:
            for p, hit in zip(self.pieces, extra):
                collides |= hit[rows if hit.shape[0] > 1 else 0, p.entry(choices, self.spec.sectors)]
        return self.free_cost_of(choices, target) + self.weights.obs * collides, collides

    def free_cost_of(self, choices: np.ndarray, target: int) -> np.ndarray:
        """[N] distance and curvature cost of the paths of rows `choices` [N, N-1] toward `target`."""
        choices = np.asarray(choices, dtype=np.int64)
        return self.weights.dist * self.dist_cost[target, choices[..., -1]] + self.curv_cost_of(choices)

    def curv_cost_of(self, choices: np.ndarray) -> np.ndarray:
        """[N] the curvature term (unweighted) of the paths of rows `choices`."""
        s = self.spec.sectors
        return sum(p.curv[p.entry(choices, s)] for p in self.pieces)

    # ------------------------------------------------------------------ dynamic programme
    def _forward(self, costs: list):
        """(value, steps): the least cost over rows 0..N-3 of every state (the last <= 3 rows, axes
        1..) given each piece's entry costs ([N or 1, E] per piece); steps[m] [N, S^4] the values
        over rows m - 3..m before row m - 3 was minimised out, from which `_finish` backtracks."""
        s = self.spec.sectors
        value = np.zeros((1, s))
        steps = {}
        for m in range(1, self.n_choices):
            p = self.pieces[m - 1]  # the piece that ends at row m
            value = value[..., None] + costs[m - 1].reshape((-1,) + (s,) * p.width)
            if value.ndim > STATE + 1:  # minimise out row m - 3
                steps[m] = value.reshape(len(value), s, -1)
                value = steps[m].min(axis=1).reshape((-1,) + (s,) * STATE)
        return value, steps

    def _finish(self, value: np.ndarray, steps: dict, target: int):
        """(cost [N], rows [N, N-1]) of the best path toward `target` from a forward pass."""
        s, n = self.spec.sectors, len(value)
        total = value + self.weights.dist * self.dist_cost[target].reshape((1,) * (value.ndim - 1) + (s,))
        flat = total.reshape(n, -1)
        best = flat.argmin(axis=1)
        rows_idx = np.arange(n)
        choices = np.zeros((n, self.n_choices), dtype=np.int64)
        width = value.ndim - 1
        choices[:, self.n_choices - width:] = np.stack(np.unravel_index(best, (s,) * width), axis=1)
        place = s ** np.arange(STATE - 1, -1, -1)
        for m in range(self.n_choices - 1, STATE - 1, -1):  # the best row m - 3 under rows m - 2..m
            choices[:, m - 3] = steps[m][rows_idx, :, choices[:, m - 2:m + 1].dot(place)].argmin(axis=1)
        return flat[rows_idx, best], choices

    def optimal(self, grids: np.ndarray, target: int, extra_collisions=None) -> PlanChoice:
        """The exact planner: the least-cost path toward `target` on each grid [N, S, N].

        `extra_collisions`, optional: per piece [N, E], entries that collide for another reason."""
        return self.optimal_all(grids, [target], extra_collisions)[0]

    def optimal_all(self, grids: np.ndarray, targets, extra_collisions=None) -> list:
        """`optimal` toward each of `targets`, from one forward pass per grid batch."""
        value, steps = self._forward(self.piece_costs(grids, extra_collisions))
        out = []
        for k in targets:
            cost, choices = self._finish(value, steps, k)
            any_cost, any_choices = self._unconstrained[k]
            collides = any_cost[0] + self.weights.obs < cost  # also when no path is free (cost inf)
            cost = np.where(collides, any_cost[0] + self.weights.obs, cost)
            choices = np.where(collides[:, None], any_choices[0][None, :], choices)
            out.append(PlanChoice(np.full(len(cost), -1, dtype=np.int64), choices, cost, collides))
        return out

    def feasible(self, grids: np.ndarray) -> np.ndarray:
        """[N] whether each grid has a free path."""
        value, _ = self._forward(self.piece_costs(grids))
        return np.isfinite(value.reshape(len(value), -1).min(axis=1))

    def dist_cost_of(self, choices: np.ndarray, target: int) -> np.ndarray:
        return self.dist_cost[target, np.asarray(choices, dtype=np.int64)[..., -1]]

    def unit_points(self) -> np.ndarray:
        """[units, k, 2] the samples of every piece's entries, all pieces in one row (the units a
        per-unit collision mask speaks of), padded by repeating an entry's last sample."""
        k = max(p.points.shape[1] for p in self.pieces)
        return np.concatenate([np.concatenate([p.points, np.repeat(p.points[:, -1:], k - p.points.shape[1], axis=1)],
                                              axis=1) for p in self.pieces])

    def unit_hits_of(self, hits: np.ndarray, choices: np.ndarray) -> np.ndarray:
        """[...] whether the paths of rows `choices` contain an entry marked in `hits` [units]."""
        s = self.spec.sectors
        return np.logical_or.reduce([hits[a + p.entry(choices, s)] for a, p in zip(self._bounds, self.pieces)])

    def extra_from_hits(self, hits: np.ndarray) -> list:
        """`optimal`'s extra_collisions for one grid from a per-unit mask [units]."""
        return [hits[None, a:b] for a, b in zip(self._bounds[:-1], self._bounds[1:])]

    def on_every_path(self) -> np.ndarray:
        """[cells] cells every path touches (a cell every entry of one piece touches)."""
        return np.logical_or.reduce([p.footprint.all(axis=0) for p in self.pieces])

    def points_of(self, choices: np.ndarray) -> np.ndarray:
        """[..., samples, 2] the samples of the paths of rows `choices` [..., N-1]."""
        return bspline.points(control_points(np.asarray(choices, dtype=np.int64), self.spec), self.samples)

    def path(self, choices: np.ndarray):
        """(control points [N+1, 2], samples [samples, 2]) of the path of rows `choices` [N-1]."""
        ctrl = control_points(np.asarray(choices, dtype=np.int64), self.spec)
        return ctrl, bspline.points(ctrl, self.samples)


@functools.lru_cache(maxsize=16)
def paths_for(spec: GridSpec, weights: CostWeights = CostWeights(), samples: int = None, inflation: float = 0.0):
    """The grid's candidate paths: a PathSet while they are few enough to enumerate (its dense
    tables are the fastest for training and batches), else a SpanPaths; both give the same costs.
    Built once per process for each geometry (they are read-only): planners share them."""
    if n_paths(spec) <= MAX_ENUMERATED:
        return PathSet(spec, weights, samples, inflation)
    return SpanPaths(spec, weights, samples, inflation)

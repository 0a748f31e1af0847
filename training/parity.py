"""Parity of the exported models with the trained PyTorch actors.

On each grid set, three figures per graph (the five actor files run one by one, and the merged
graph the runtime uses), all against PyTorch:
- the max absolute difference of `probs`;
- the grids whose argmax action differs in any actor and column, each such column reported with
  its probability margin on both sides (top probability minus that of the other side's row);
- the planned paths through the whole runtime planner (`deploy.planner.Planner`, Algorithm 1 with
  its fallbacks): for every grid and each of the five normalized targets as the goal, the plan from
  onnxruntime (one grid per call, as on the car) against the plan from the PyTorch probabilities.

Ties: rows that see the same inputs tie in exact arithmetic, but neither torch's nor onnxruntime's
float32 convolution gives every position bit-identical arithmetic, so such a tie comes out as two
probabilities a few ulps apart, on either side and in either order; with logits of up to 180 (as
actors trained without the logit penalty have), one ulp of a logit moves a probability near 0.5 by
4e-6. A disagreement whose margins
are both at most `tie_tol` (the command's default: the probs tolerance, 1e-5, since rows that agree
within the tolerance cannot be told apart at it) is a tie: it is reported like any other, counted
apart, and does not fail parity; every other disagreement does. A plan that differs only because
of ties counts the same way.

`exhaustive` does the first two over all 2^25 binary grids of the paper's 5 x 5 grid, in batches,
against the merged graph (a finer grid has too many: 2^49 on 7 x 7). Other grid sizes: the grid
sets and the planner take their shape from the models' grid.
"""
import copy
import dataclasses
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np
import torch

from smartbsp.grid import RINGS, SECTORS, GridSpec
from smartbsp.paths import probs_to_choices

log = logging.getLogger("smartbsp.verify")

TOL = 1e-5
TIE_TOL = 1e-5
CELLS = SECTORS * RINGS  # the exhaustive check's 5 x 5 grid
N_BINARY = 1 << CELLS
ORT_CHUNK = 1 << 12  # onnxruntime runs the merged graph fastest per grid on a few thousand at once


def edge_grids(spec: GridSpec = GridSpec()) -> np.ndarray:
    """All free, all occupied, each single occupied cell, each single free cell: [2 + 2 S R, S, R]."""
    shape = spec.shape
    eye = np.eye(spec.cells, dtype=np.float32).reshape((-1,) + shape)
    return np.concatenate([np.ones((1,) + shape, np.float32), np.zeros((1,) + shape, np.float32), 1.0 - eye, eye])


def binary_grids(start: int, stop: int) -> np.ndarray:
    """Grids number start..stop-1 of the 2^25 binary grids: bit r*5+c of the number set = cell (r, c) occupied."""
    idx = np.arange(start, stop, dtype=np.int64)
    bits = (idx[:, None] >> np.arange(CELLS, dtype=np.int64)) & 1
    return (1 - bits).astype(np.float32).reshape(-1, SECTORS, RINGS)


def grid_text(grid: np.ndarray) -> str:
    """A grid as rows of '.' (free) and '#' (occupied), row 0 (leftmost sector) first."""
    return "/".join("".join("." if v > 0.5 else "#" for v in row) for row in np.asarray(grid))


def torch_probs(actors, batch: int = 1 << 14, channels_last: bool = False, double: bool = False
                ) -> Callable[[np.ndarray], np.ndarray]:
    """probs_fn(grids [N,S,R]) -> [N, S actors, S, R] from the PyTorch actors' own forward, in batches.

    `channels_last` runs the same modules with channels-last tensors, which torch's CPU convolution
    runs about twice as fast on these 5x5 grids (the results differ from the default layout by
    about 1e-7); the exhaustive check uses it. `double` runs float64 copies of the modules: the exact
    function to float32's eyes, against which both float32 implementations' own errors show.
    """
    if double:
        actors = [copy.deepcopy(a).double() for a in actors]
    if channels_last:
        actors = [copy.deepcopy(a).to(memory_format=torch.channels_last) for a in actors]

    def probs(grids: np.ndarray) -> np.ndarray:
        grids = np.ascontiguousarray(grids, dtype=np.float32)
        shape = grids.shape[-2:]
        x = torch.from_numpy(grids.reshape((-1, 1) + shape))
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        if double:
            x = x.double()
        out = []
        with torch.inference_mode():
            for start in range(0, x.shape[0], batch):
                part = x[start:start + batch]
                out.append(torch.stack([a(part) for a in actors], dim=1).numpy())
        if double:
            return np.concatenate(out).astype(np.float64) if out else np.zeros((0, len(actors)) + shape)
        return np.concatenate(out) if out else np.zeros((0, len(actors)) + shape, np.float32)

    return probs


@dataclass(frozen=True)
class Disagreement:
    """One actor column whose argmax row differs; margins are each side's top probability minus its
    probability of the other side's row (0 for an exact tie)."""

    graph: str  # "files" or "merged"
    grid: int  # index in the grid set (the grid's number for the exhaustive set)
    grid_text: str
    actor: int
    column: int
    torch_row: int
    onnx_row: int
    torch_margin: float
    onnx_margin: float
    tie: bool  # both margins within the tie tolerance


@dataclass(frozen=True)
class GraphFigures:
    """One graph (files or merged) against PyTorch on one grid set."""

    max_abs_diff: float
    argmax_mismatch_grids: int  # grids with an argmax difference that is not a tie
    path_mismatch_grids: int  # grids whose argmax path (its rows) of an actor differs, ties aside
    tie_grids: int = 0  # grids whose only argmax differences are ties
    max_abs_diff_float64: float = float("nan")  # against torch in float64: this graph's own float32 error

    def ok(self, tol: float) -> bool:
        return self.max_abs_diff <= tol and self.argmax_mismatch_grids == 0 and self.path_mismatch_grids == 0


@dataclass(frozen=True)
class SetFigures:
    name: str
    grids: int
    graphs: dict  # "files" / "merged" -> GraphFigures
    min_torch_margin: float  # the closest call in PyTorch: smallest top-1 minus top-2 probability of any column
    torch_ties: int  # columns whose top two PyTorch probabilities are exactly equal
    planner_plans: int = 0
    planner_mismatches: int = 0
    planner_tie_plans: int = 0  # plans that differ only because of argmax ties
    torch_float32_error: float = float("nan")  # torch float32 against torch float64: the floor of any parity
    disagreements: Tuple[Disagreement, ...] = ()
    seconds: float = 0.0

    def ok(self, tol: float) -> bool:
        return all(g.ok(tol) for g in self.graphs.values()) and self.planner_mismatches == 0


def top2_margin(probs: np.ndarray) -> np.ndarray:
    """[..., 4] top-1 minus top-2 probability over the rows of columns 1..4 (the used columns)."""
    used = np.sort(np.asarray(probs)[..., :, 1:], axis=-2)
    return used[..., -1, :] - used[..., -2, :]


def disagreements(graph: str, grids: np.ndarray, ref: np.ndarray, got: np.ndarray, offset: int = 0,
                  tie_tol: float = TIE_TOL) -> List[Disagreement]:
    """Every actor column of every grid whose argmax differs between `ref` (torch) and `got` (onnx)."""
    a_ref, a_got = probs_to_choices(ref), probs_to_choices(got)  # [N, actors, 4]
    out = []
    for n, k, j in zip(*np.nonzero(a_ref != a_got)):
        col = j + 1
        tr, orow = int(a_ref[n, k, j]), int(a_got[n, k, j])
        tm = float(ref[n, k, tr, col] - ref[n, k, orow, col])
        om = float(got[n, k, orow, col] - got[n, k, tr, col])
        out.append(Disagreement(graph, int(n) + offset, grid_text(grids[n]), int(k), int(col), tr, orow, tm, om,
                                tm <= tie_tol and om <= tie_tol))
    return out


def graph_figures(grids: np.ndarray, ref: np.ndarray, got: np.ndarray, graph: str = "merged", offset: int = 0,
                  tie_tol: float = TIE_TOL) -> Tuple[GraphFigures, List[Disagreement]]:
    """Figures of one graph against torch on one batch, and its disagreements."""
    found = disagreements(graph, grids, ref, got, offset, tie_tol)
    real = {d.grid - offset for d in found if not d.tie}
    tied = {d.grid - offset for d in found} - real
    paths = np.any(probs_to_choices(ref) != probs_to_choices(got), axis=(1, 2))
    paths[list(tied)] = False
    figures = GraphFigures(float(np.max(np.abs(got - ref))) if ref.size else 0.0, len(real), int(paths.sum()),
                           len(tied))
    return figures, found


class _TorchLookup:
    """Actors for the planner whose probs are PyTorch's, precomputed per distinct grid."""

    def __init__(self, grids: np.ndarray, probs: np.ndarray):
        self._table = {g.tobytes(): p for g, p in zip(np.ascontiguousarray(grids, np.float32), probs)}

    def probs(self, grids: np.ndarray) -> np.ndarray:
        return np.stack([self._table[g.tobytes()] for g in np.ascontiguousarray(grids, np.float32)])


def grid_points(grid: np.ndarray, spec: GridSpec) -> np.ndarray:
    """Body-frame points [M, 2] that bin to `grid`: the centre of every occupied cell."""
    occupied = np.asarray(grid).reshape(spec.shape) < 0.5
    return spec.cell_centers()[occupied]


def planner_parity(grids: np.ndarray, ref: np.ndarray, runtime, spec: GridSpec, tie_tol: float = TIE_TOL
                   ) -> Tuple[int, int, int, List[Disagreement]]:
    """(plans, mismatching plans, plans differing by ties only, the argmax disagreements behind them):
    the runtime planner with onnxruntime against it with PyTorch's probs.

    For every grid and every normalized target as the goal; a plan matches when its source,
    target sector, control points and cost are identical. A differing plan is a tie when the
    onnxruntime probs of that grid (one grid per call, as the planner ran it) differ from torch's
    in argmax only by ties.
    """
    from deploy.planner import Planner, PlannerConfig

    config = PlannerConfig(spec=spec)
    onnx_planner = Planner(runtime, config)
    torch_planner = Planner(_TorchLookup(grids, ref), config)
    goals = spec.targets()
    plans = mismatches = ties = 0
    reported = []
    for n, grid in enumerate(grids):
        points = grid_points(grid, spec)
        found = None
        for goal in goals:
            a, b = onnx_planner.plan(points, goal), torch_planner.plan(points, goal)
            plans += 1
            if (a.source, a.chosen_actor, a.ok) != (b.source, b.chosen_actor, b.ok) or not (
                    np.array_equal(a.control_points, b.control_points) and a.cost == b.cost):
                if found is None:
                    found = disagreements("planner, 1 grid per call", grid[None], ref[n:n + 1],
                                          runtime.probs(grid[None]), n, tie_tol)
                    reported += found
                if found and all(d.tie for d in found):
                    ties += 1
                else:
                    mismatches += 1
    return plans, mismatches, ties, reported


def compare_set(name: str, grids: np.ndarray, reference: Callable, runtime, spec: GridSpec,
                planner_samples: Optional[int] = None, tie_tol: float = TIE_TOL,
                reference64: Optional[Callable] = None) -> SetFigures:
    """All figures for one grid set; `runtime` is a deploy.actors.OnnxActors; `reference64` (optional)
    the float64 torch actors."""
    t0 = time.perf_counter()
    ref = reference(grids)
    ref64 = reference64(grids) if reference64 is not None and len(grids) else None
    figures, found = {}, []
    for graph, got in (("files", runtime.probs_per_file(grids)), ("merged", runtime.probs(grids))):
        figures[graph], d = graph_figures(grids, ref, got, graph, tie_tol=tie_tol)
        if ref64 is not None:
            figures[graph] = dataclasses.replace(figures[graph], max_abs_diff_float64=float(np.abs(got - ref64).max()))
        found += d
    margin = top2_margin(ref)
    n_plan = len(grids) if planner_samples is None else min(planner_samples, len(grids))
    plans, mismatches, ties, behind = (planner_parity(grids[:n_plan], ref[:n_plan], runtime, spec, tie_tol)
                                       if n_plan else (0, 0, 0, []))
    floor = float(np.abs(ref - ref64).max()) if ref64 is not None else float("nan")
    return SetFigures(name, len(grids), figures, float(margin.min()) if margin.size else float("nan"),
                      int((margin == 0).sum()), plans, mismatches, ties, floor, tuple(found + behind),
                      time.perf_counter() - t0)


@dataclass
class ExhaustiveFigures:
    grids: int = 0
    max_abs_diff: float = 0.0
    argmax_mismatch_grids: int = 0
    path_mismatch_grids: int = 0
    tie_grids: int = 0
    min_torch_margin: float = float("inf")
    torch_ties: int = 0
    disagreements: List[Disagreement] = field(default_factory=list)
    seconds: float = 0.0

    def ok(self, tol: float) -> bool:
        return self.max_abs_diff <= tol and self.argmax_mismatch_grids == 0 and self.path_mismatch_grids == 0


def exhaustive(reference: Callable, runtime, batch: int = 1 << 16, stop: int = N_BINARY,
               progress: bool = True, on_disagreement: Optional[Callable[[Disagreement], None]] = None,
               tie_tol: float = TIE_TOL) -> ExhaustiveFigures:
    """PyTorch against the merged graph on binary grids 0..stop-1 (all 2^25 by default)."""
    figures = ExhaustiveFigures()
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=stop, unit="grid", unit_scale=True, desc="2^25 grids", smoothing=0.1)
    def reference_batch(start):
        grids = binary_grids(start, min(start + batch, stop))
        return grids, reference(grids)

    starts = range(0, stop, batch)
    # PyTorch works on the next batch in a thread while onnxruntime runs this one: both release
    # the GIL, so the two halves of the check use two cores
    pool = ThreadPoolExecutor(max_workers=1)
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)  # one core for PyTorch, the other for onnxruntime (one intra-op thread)
    pending = pool.submit(reference_batch, starts[0]) if len(starts) else None
    try:
        for n, start in enumerate(starts):
            grids, ref = pending.result()
            if n + 1 < len(starts):
                pending = pool.submit(reference_batch, starts[n + 1])
            got = np.concatenate([runtime.probs(grids[i:i + ORT_CHUNK]) for i in range(0, len(grids), ORT_CHUNK)])
            g, found = graph_figures(grids, ref, got, "merged", start, tie_tol)
            figures.grids += len(grids)
            figures.max_abs_diff = max(figures.max_abs_diff, g.max_abs_diff)
            figures.argmax_mismatch_grids += g.argmax_mismatch_grids
            figures.path_mismatch_grids += g.path_mismatch_grids
            figures.tie_grids += g.tie_grids
            margin = top2_margin(ref)
            figures.min_torch_margin = min(figures.min_torch_margin, float(margin.min()))
            figures.torch_ties += int((margin == 0).sum())
            for d in found:
                figures.disagreements.append(d)
                if on_disagreement is not None:
                    on_disagreement(d)
            if bar is not None:
                bar.update(len(grids))
                bar.set_postfix(diff=f"{figures.max_abs_diff:.1e}", argmax=figures.argmax_mismatch_grids,
                                ties=figures.tie_grids)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        torch.set_num_threads(torch_threads)
        if bar is not None:
            bar.close()
    figures.seconds = time.perf_counter() - t0
    return figures


def dataset_sets(datasets: Sequence[str], samples: int, seed: int, spec: GridSpec = GridSpec()
                 ) -> List[Tuple[str, np.ndarray]]:
    from smartbsp.datasets import make_grids

    return [(name, make_grids(name, samples, seed, spec)) for name in datasets] + [("edge cases", edge_grids(spec))]

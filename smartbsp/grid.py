"""The polar grid: geometry from the sensor's field of view, range, sectors S and rings N; scan binning.

Conventions (docs/planner.md): body frame x forward, y left, angles counter-clockwise. Grid array
float32 [S, N] = [sector row, ring column] (5 x 5 for the paper); row 0 is the leftmost sector
(+fov/2 side), column 0 the nearest ring; 1.0 free, 0.0 occupied. Rings are R/(N+1) wide and the
innermost (0..R/(N+1)) is dropped.

Border rule: cells are half-open. A point exactly on the border between two rings belongs to the
outer ring, one exactly on the border between two sectors to the sector on its right (the higher
row index). The outer edges are closed: r == R is in ring 4, angle == -fov/2 in row 4. Borders are
compared with a tolerance of 1e-9 (relative to a cell's size) so that rounding does not decide.
"""
import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

SECTORS = 5  # the paper's grid, the default
RINGS = 5
MIN_SECTORS = 2
MIN_RINGS = 3  # a cubic B-spline needs four control points: A1, A2 and at least two chosen ones
_BORDER_EPS = 1e-9


@dataclass(frozen=True)
class GridSpec:
    """Grid geometry. Paper defaults: fov 100 deg, range 3.0 m, 5 sectors x 5 rings; occupied at
    `min_points` points."""

    fov_deg: float = 100.0
    range_m: float = 3.0
    min_points: int = 1
    shadow: bool = False  # every cell behind the first occupied one in a sector counts as occupied
    sectors: int = SECTORS
    rings: int = RINGS

    def __post_init__(self):
        if not (0.0 < self.fov_deg <= 360.0) or not math.isfinite(self.fov_deg):
            raise ValueError(f"fov_deg must be in (0, 360], got {self.fov_deg}")
        if not (self.range_m > 0.0) or not math.isfinite(self.range_m):
            raise ValueError(f"range_m must be positive, got {self.range_m}")
        if int(self.min_points) != self.min_points or self.min_points < 1:
            raise ValueError(f"min_points must be a positive integer, got {self.min_points}")
        for name, least in (("sectors", MIN_SECTORS), ("rings", MIN_RINGS)):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < least:
                raise ValueError(f"{name} must be an integer >= {least}, got {value!r}")
            object.__setattr__(self, name, int(value))

    @property
    def shape(self) -> tuple:
        """(sectors, rings): the grid array's shape."""
        return (self.sectors, self.rings)

    @property
    def cells(self) -> int:
        return self.sectors * self.rings

    @property
    def inner_code(self) -> int:
        """`cell_codes`' code of a point in the field of view closer than the inner radius."""
        return self.cells

    @property
    def outside_code(self) -> int:
        """`cell_codes`' code of a point outside the field of view or beyond range, or not finite."""
        return self.cells + 1

    @property
    def ring_width(self) -> float:
        return self.range_m / (self.rings + 1)

    @property
    def inner_radius(self) -> float:
        return self.ring_width

    @property
    def ring_edges(self) -> np.ndarray:
        """The N+1 radii bounding rings 0..N-1: R/(N+1), 2R/(N+1), ..., R."""
        return self.ring_width * np.arange(1, self.rings + 2, dtype=np.float64)

    @property
    def ring_centers(self) -> np.ndarray:
        return self.ring_width * (np.arange(self.rings, dtype=np.float64) + 1.5)

    @property
    def half_fov_rad(self) -> float:
        return math.radians(self.fov_deg) / 2.0

    @property
    def sector_width_rad(self) -> float:
        return math.radians(self.fov_deg) / self.sectors

    @property
    def sector_edges_rad(self) -> np.ndarray:
        """The S+1 angles bounding rows 0..S-1, from +fov/2 down to -fov/2."""
        return self.half_fov_rad - self.sector_width_rad * np.arange(self.sectors + 1, dtype=np.float64)

    @property
    def sector_centers_rad(self) -> np.ndarray:
        return self.half_fov_rad - self.sector_width_rad * (np.arange(self.sectors, dtype=np.float64) + 0.5)

    def cell_centers(self) -> np.ndarray:
        """[S, N, 2] body-frame xy of the polar centre of every cell, indexed [row, column]."""
        theta = self.sector_centers_rad[:, None]
        r = self.ring_centers[None, :]
        return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)

    def targets(self) -> np.ndarray:
        """[S, 2] the normalized targets G_0..G_{S-1}: centres of the outermost ring's cells, row 0 leftmost."""
        return self.cell_centers()[:, self.rings - 1]

    def to_dict(self) -> dict:
        return {"fov_deg": self.fov_deg, "range_m": self.range_m, "sectors": self.sectors, "rings": self.rings}

    def replace(self, **changes) -> "GridSpec":
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, grid: dict) -> "GridSpec":
        """The geometry of a manifest's or checkpoint.json's `grid` (KeyError, TypeError or ValueError
        if it is not one). Values must be JSON numbers: a string such as "100" is refused, not
        converted; `sectors` and `rings` default to the paper's 5 x 5 when absent."""
        values = [grid[key] for key in ("fov_deg", "range_m")]
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in values):
            raise TypeError(f"fov_deg and range_m must be numbers, got {values[0]!r} and {values[1]!r}")
        sectors, rings = grid.get("sectors", SECTORS), grid.get("rings", RINGS)
        for value in (sectors, rings):
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"sectors and rings must be integers, got {value!r}")
        return cls(fov_deg=float(values[0]), range_m=float(values[1]), sectors=sectors, rings=rings)

    def matches(self, grid: dict, tol: float = 1e-9) -> bool:
        """Whether a manifest's `grid` entry describes this geometry, sectors and rings included
        (numbers only, as `from_dict`)."""
        GridSpec.from_dict(grid)
        return (
            abs(float(grid["fov_deg"]) - self.fov_deg) <= tol
            and abs(float(grid["range_m"]) - self.range_m) <= tol
            and grid.get("sectors", SECTORS) == self.sectors
            and grid.get("rings", RINGS) == self.rings
        )


def polar(points: np.ndarray):
    """(r, theta) of body-frame points [N, 2]; NaN for non-finite points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x, y = pts[:, 0], pts[:, 1]
    with np.errstate(invalid="ignore"):
        return np.sqrt(x * x + y * y), np.arctan2(y, x)


INNER = SECTORS * RINGS  # the 5 x 5 grid's GridSpec.inner_code
OUTSIDE = INNER + 1  # the 5 x 5 grid's GridSpec.outside_code


@functools.lru_cache(maxsize=16)
def _code_tables(spec: GridSpec):
    """The borders `cell_codes` looks points up in, and its table from (angle slot, radius slot) to a code.

    A slot is the number of borders below a value (`np.searchsorted`); NaN sorts after every
    border, into the last slot. Radii count borders at or below them (side "right": a point on a
    ring border is in the outer ring) and have slots 0 (inner disc), 1..N (rings 0..N-1) and N+1
    (beyond range). Angles count borders strictly below them (side "left": a point on a sector border
    is in the sector on its right, the lower angle) and have slots 0 (right of the fov), 1..S (rows
    S-1..0) and S+1 (left of it). The outer edges are closed, and every border is moved outward by the tolerance.
    """
    w, sw, half = spec.ring_width, spec.sector_width_rad, spec.half_fov_rad
    sectors, rings = spec.shape
    ring_borders = np.append((np.arange(1, rings + 1) - _BORDER_EPS) * w,
                             np.nextafter(spec.range_m * (1.0 + _BORDER_EPS), np.inf))
    # row j >= k where theta <= half - (k - eps) * sw; the fov's right edge -half - eps * sw is closed
    angle_borders = np.append(np.nextafter(-half - sw * _BORDER_EPS, -np.inf),
                              half - (np.arange(sectors - 1, -1, -1) - _BORDER_EPS) * sw)
    table = np.full((sectors + 2, rings + 2), spec.outside_code, dtype=np.int64)
    table[1:sectors + 1, 0] = spec.inner_code
    table[1:sectors + 1, 1:rings + 1] = np.arange(spec.cells).reshape(sectors, rings)[::-1]
    return ring_borders, angle_borders, table.reshape(-1)


def cell_codes(r: np.ndarray, theta: np.ndarray, spec: GridSpec) -> np.ndarray:
    """[N] the cell code of each point in polar form: its cell row * rings + column, `spec.inner_code`
    for a point in the field of view closer than the inner radius, `spec.outside_code` for any other.

    Points beyond range, outside the field of view or not finite are OUTSIDE (the published code
    wraps near points into the outer ring; that is not done here).
    """
    angle_slot, ring_slot = polar_slots(r, theta, spec)
    return _code_tables(spec)[2][angle_slot * (spec.rings + 2) + ring_slot]


def polar_slots(r: np.ndarray, theta: np.ndarray, spec: GridSpec):
    """(angle slot, radius slot) [N] of points in polar form, each 0..S+1 / 0..R+1 (see
    `_code_tables`): neighbouring cells differ by one in one slot."""
    ring_borders, angle_borders, _ = _code_tables(spec)
    return np.searchsorted(angle_borders, theta, side="left"), np.searchsorted(ring_borders, r, side="right")


def cell_of_polar(r: np.ndarray, theta: np.ndarray, spec: GridSpec):
    """(row, column, inside): `inside` [N] marks the points that bin; `row` and `column` are the
    cells of those points only, in order (see `cell_codes`)."""
    codes = cell_codes(r, theta, spec)
    inside = codes < spec.inner_code
    cells = codes[inside]
    return cells // spec.rings, cells % spec.rings, inside


def cell_of_points(points: np.ndarray, spec: GridSpec):
    """(row, column, inside) for body-frame points [N, 2] (see `cell_of_polar`)."""
    return cell_of_polar(*polar(points), spec)


def grid_of_counts(counts: np.ndarray, spec: GridSpec) -> np.ndarray:
    """The float32 [S, N] grid (1 free, 0 occupied) from the number of points in each cell [S * N]."""
    occupied = (counts >= spec.min_points).reshape(spec.shape)
    if spec.shadow:
        occupied = np.logical_or.accumulate(occupied, axis=1)
    return (~occupied).astype(np.float32)


def bin_polar(r: np.ndarray, theta: np.ndarray, spec: GridSpec = GridSpec()) -> np.ndarray:
    """Bin points in polar form into the float32 [S, N] grid (1 free, 0 occupied)."""
    counts = np.bincount(cell_codes(r, theta, spec), minlength=spec.outside_code + 1)
    return grid_of_counts(counts[:spec.inner_code], spec)


def bin_points(points: np.ndarray, spec: GridSpec = GridSpec()) -> np.ndarray:
    """Bin body-frame points [N, 2] into the float32 [S, N] grid (1 free, 0 occupied)."""
    return bin_polar(*polar(points), spec)


def scan_to_points(ranges, angle_min: float, angle_increment: float) -> np.ndarray:
    """A LaserScan (ranges with angle_min, angle_increment) as body-frame points [N, 2].

    Non-finite ranges stay non-finite points, which `bin_points` skips.
    """
    r = np.asarray(ranges, dtype=np.float64).reshape(-1)
    return r[:, None] * _beam_directions(float(angle_min), float(angle_increment), r.size)


@functools.lru_cache(maxsize=8)
def _beam_directions(angle_min: float, angle_increment: float, beams: int) -> np.ndarray:
    """[beams, 2] unit vectors of a scan's beams: a driver's or the twin's scans repeat their angles."""
    angles = angle_min + angle_increment * np.arange(beams, dtype=np.float64)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    directions.setflags(write=False)
    return directions


def bin_scan(ranges, angle_min: float, angle_increment: float, spec: GridSpec = GridSpec()) -> np.ndarray:
    """Bin a LaserScan into the grid (see `bin_points`)."""
    return bin_points(scan_to_points(ranges, angle_min, angle_increment), spec)


def _cell_bounds(spec: GridSpec):
    """(r0, r1, t_hi, t_lo) [S * N] of every cell, row-major."""
    edges_r, edges_t = spec.ring_edges, spec.sector_edges_rad
    return (np.tile(edges_r[:-1], spec.sectors), np.tile(edges_r[1:], spec.sectors),
            np.repeat(edges_t[:-1], spec.rings), np.repeat(edges_t[1:], spec.rings))


def _distance_to_cell(pts, r, theta, r0, r1, t_hi, t_lo) -> np.ndarray:
    """[N] distance from points (xy [N, 2], polar r, theta [N]) to the annular sector r0..r1, t_lo..t_hi.

    Inside its angular span the distance is radial; outside it the nearest boundary point lies on
    one of the two radial edges (an arc's nearest point to a point beyond its span is an end point,
    which both edges contain), so it is a point-segment distance."""
    centre = 0.5 * (t_hi + t_lo)
    rel = np.angle(np.exp(1j * (theta - centre)))  # wrapped to (-pi, pi]
    within = np.abs(rel) <= 0.5 * (t_hi - t_lo)
    radial = np.maximum(np.maximum(r0 - r, r - r1), 0.0)
    best = np.full(radial.shape, np.inf)
    for edge in (t_hi, t_lo):
        ux, uy = np.cos(edge), np.sin(edge)
        along = np.clip(pts[:, 0] * ux + pts[:, 1] * uy, r0, r1)
        best = np.minimum(best, np.hypot(pts[:, 0] - along * ux, pts[:, 1] - along * uy))
    return np.where(within, radial, best)


def distance_to_cells(points: np.ndarray, spec: GridSpec) -> np.ndarray:
    """[N, S * N] exact Euclidean distance from each point to each cell (0 inside), cells row-major.

    Valid for sectors narrower than 180 degrees, which S >= 2 sectors of a fov <= 360 deg always are.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    r, theta = np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])
    return np.stack([_distance_to_cell(pts, r, theta, *b) for b in zip(*_cell_bounds(spec))], axis=1)


def cells_within(points: np.ndarray, spec: GridSpec, distance: float) -> np.ndarray:
    """[N, S * N] whether each point lies within `distance` of each cell: `distance_to_cells(...) <=
    distance`, computed only for the points a cell's ring band and widened angular span can reach
    (a point at radius r > d within d of a cell deviates at most asin(d / r) from its span)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    r, theta = np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        widen = np.where(r > distance, np.arcsin(np.minimum(distance / r, 1.0)), np.pi) + 1e-9
    out = np.zeros((len(pts), spec.cells), dtype=bool)
    for cell, (r0, r1, t_hi, t_lo) in enumerate(zip(*_cell_bounds(spec))):
        rel = np.abs(np.angle(np.exp(1j * (theta - 0.5 * (t_hi + t_lo)))))
        near = np.flatnonzero((r >= r0 - distance) & (r <= r1 + distance) & (rel <= 0.5 * (t_hi - t_lo) + widen))
        d = _distance_to_cell(pts[near], r[near], theta[near], r0, r1, t_hi, t_lo)
        out[near[d <= distance], cell] = True
    return out

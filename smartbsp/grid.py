"""The 5x5 polar grid: geometry from the sensor's field of view and range, and scan binning.

Conventions (docs/planner.md): body frame x forward, y left, angles counter-clockwise. Grid array
float32 [5, 5] = [sector row, ring column]; row 0 is the leftmost sector (+fov/2 side), column 0
the nearest ring; 1.0 free, 0.0 occupied. Rings are R/6 wide and the innermost (0..R/6) is dropped.

Border rule: cells are half-open. A point exactly on the border between two rings belongs to the
outer ring, one exactly on the border between two sectors to the sector on its right (the higher
row index). The outer edges are closed: r == R is in ring 4, angle == -fov/2 in row 4. Borders are
compared with a tolerance of 1e-9 (relative to a cell's size) so that rounding does not decide.
"""
import functools
import math
from dataclasses import dataclass

import numpy as np

SECTORS = 5
RINGS = 5
_BORDER_EPS = 1e-9


@dataclass(frozen=True)
class GridSpec:
    """Grid geometry. Paper defaults: fov 100 deg, range 3.0 m; occupied at `min_points` points."""

    fov_deg: float = 100.0
    range_m: float = 3.0
    min_points: int = 1
    shadow: bool = False  # every cell behind the first occupied one in a sector counts as occupied

    def __post_init__(self):
        if not (0.0 < self.fov_deg <= 360.0) or not math.isfinite(self.fov_deg):
            raise ValueError(f"fov_deg must be in (0, 360], got {self.fov_deg}")
        if not (self.range_m > 0.0) or not math.isfinite(self.range_m):
            raise ValueError(f"range_m must be positive, got {self.range_m}")
        if int(self.min_points) != self.min_points or self.min_points < 1:
            raise ValueError(f"min_points must be a positive integer, got {self.min_points}")

    @property
    def ring_width(self) -> float:
        return self.range_m / (RINGS + 1)

    @property
    def inner_radius(self) -> float:
        return self.ring_width

    @property
    def ring_edges(self) -> np.ndarray:
        """The 6 radii bounding rings 0..4: R/6, 2R/6, ..., R."""
        return self.ring_width * np.arange(1, RINGS + 2, dtype=np.float64)

    @property
    def ring_centers(self) -> np.ndarray:
        return self.ring_width * (np.arange(RINGS, dtype=np.float64) + 1.5)

    @property
    def half_fov_rad(self) -> float:
        return math.radians(self.fov_deg) / 2.0

    @property
    def sector_width_rad(self) -> float:
        return math.radians(self.fov_deg) / SECTORS

    @property
    def sector_edges_rad(self) -> np.ndarray:
        """The 6 angles bounding rows 0..4, from +fov/2 down to -fov/2."""
        return self.half_fov_rad - self.sector_width_rad * np.arange(SECTORS + 1, dtype=np.float64)

    @property
    def sector_centers_rad(self) -> np.ndarray:
        return self.half_fov_rad - self.sector_width_rad * (np.arange(SECTORS, dtype=np.float64) + 0.5)

    def cell_centers(self) -> np.ndarray:
        """[5, 5, 2] body-frame xy of the polar centre of every cell, indexed [row, column]."""
        theta = self.sector_centers_rad[:, None]
        r = self.ring_centers[None, :]
        return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=-1)

    def targets(self) -> np.ndarray:
        """[5, 2] the normalized targets G_0..G_4: centres of the ring-4 cells, row 0 leftmost."""
        return self.cell_centers()[:, RINGS - 1]

    def to_dict(self) -> dict:
        return {"fov_deg": self.fov_deg, "range_m": self.range_m, "sectors": SECTORS, "rings": RINGS}

    @classmethod
    def from_dict(cls, grid: dict) -> "GridSpec":
        """The geometry of a manifest's or checkpoint.json's `grid` (KeyError, TypeError or ValueError
        if it is not one; `matches` then checks its sectors and rings). Values must be JSON numbers:
        a string such as "100" is refused, not converted."""
        values = [grid[key] for key in ("fov_deg", "range_m")]
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in values):
            raise TypeError(f"fov_deg and range_m must be numbers, got {values[0]!r} and {values[1]!r}")
        return cls(fov_deg=float(values[0]), range_m=float(values[1]))

    def matches(self, grid: dict, tol: float = 1e-9) -> bool:
        """Whether a manifest's `grid` entry describes this geometry (numbers only, as `from_dict`)."""
        GridSpec.from_dict(grid)
        return (
            abs(float(grid["fov_deg"]) - self.fov_deg) <= tol
            and abs(float(grid["range_m"]) - self.range_m) <= tol
            and int(grid.get("sectors", SECTORS)) == SECTORS
            and int(grid.get("rings", RINGS)) == RINGS
        )


def polar(points: np.ndarray):
    """(r, theta) of body-frame points [N, 2]; NaN for non-finite points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    x, y = pts[:, 0], pts[:, 1]
    with np.errstate(invalid="ignore"):
        return np.sqrt(x * x + y * y), np.arctan2(y, x)


INNER = SECTORS * RINGS  # cell code of a point in the field of view closer than the inner radius
OUTSIDE = INNER + 1  # cell code of a point outside the field of view or beyond range, or not finite


@functools.lru_cache(maxsize=16)
def _code_tables(spec: GridSpec):
    """The borders `cell_codes` looks points up in, and its table from (angle slot, radius slot) to a code.

    A slot is the number of borders below a value (`np.searchsorted`); NaN sorts after every
    border, into the last slot. Radii count borders at or below them (side "right": a point on a
    ring border is in the outer ring) and have slots 0 (inner disc), 1..5 (rings 0..4) and 6 (beyond
    range). Angles count borders strictly below them (side "left": a point on a sector border is in
    the sector on its right, the lower angle) and have slots 0 (right of the fov), 1..5 (rows 4..0)
    and 6 (left of it). The outer edges are closed, and every border is moved outward by the tolerance.
    """
    w, sw, half = spec.ring_width, spec.sector_width_rad, spec.half_fov_rad
    ring_borders = np.append((np.arange(1, RINGS + 1) - _BORDER_EPS) * w,
                             np.nextafter(spec.range_m * (1.0 + _BORDER_EPS), np.inf))
    # row j >= k where theta <= half - (k - eps) * sw; the fov's right edge -half - eps * sw is closed
    angle_borders = np.append(np.nextafter(-half - sw * _BORDER_EPS, -np.inf),
                              half - (np.arange(SECTORS - 1, -1, -1) - _BORDER_EPS) * sw)
    table = np.full((SECTORS + 2, RINGS + 2), OUTSIDE, dtype=np.int64)
    table[1:SECTORS + 1, 0] = INNER
    table[1:SECTORS + 1, 1:RINGS + 1] = np.arange(SECTORS * RINGS).reshape(SECTORS, RINGS)[::-1]
    return ring_borders, angle_borders, table.reshape(-1)


def cell_codes(r: np.ndarray, theta: np.ndarray, spec: GridSpec) -> np.ndarray:
    """[N] the cell code of each point in polar form: its cell row * 5 + column (0..24), INNER for a
    point in the field of view closer than the inner radius, OUTSIDE for any other point.

    Points beyond range, outside the field of view or not finite are OUTSIDE (the published code
    wraps near points into the outer ring; that is not done here).
    """
    ring_borders, angle_borders, table = _code_tables(spec)
    ring_slot = np.searchsorted(ring_borders, r, side="right")
    angle_slot = np.searchsorted(angle_borders, theta, side="left")
    return table[angle_slot * (RINGS + 2) + ring_slot]


def cell_of_polar(r: np.ndarray, theta: np.ndarray, spec: GridSpec):
    """(row, column, inside): `inside` [N] marks the points that bin; `row` and `column` are the
    cells of those points only, in order (see `cell_codes`)."""
    codes = cell_codes(r, theta, spec)
    inside = codes < INNER
    cells = codes[inside]
    return cells // RINGS, cells % RINGS, inside


def cell_of_points(points: np.ndarray, spec: GridSpec):
    """(row, column, inside) for body-frame points [N, 2] (see `cell_of_polar`)."""
    return cell_of_polar(*polar(points), spec)


def grid_of_counts(counts: np.ndarray, spec: GridSpec) -> np.ndarray:
    """The float32 [5, 5] grid (1 free, 0 occupied) from the number of points in each cell [25]."""
    occupied = (counts >= spec.min_points).reshape(SECTORS, RINGS)
    if spec.shadow:
        occupied = np.logical_or.accumulate(occupied, axis=1)
    return (~occupied).astype(np.float32)


def bin_polar(r: np.ndarray, theta: np.ndarray, spec: GridSpec = GridSpec()) -> np.ndarray:
    """Bin points in polar form into the float32 [5, 5] grid (1 free, 0 occupied)."""
    return grid_of_counts(np.bincount(cell_codes(r, theta, spec), minlength=OUTSIDE + 1)[:INNER], spec)


def bin_points(points: np.ndarray, spec: GridSpec = GridSpec()) -> np.ndarray:
    """Bin body-frame points [N, 2] into the float32 [5, 5] grid (1 free, 0 occupied)."""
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


def distance_to_cells(points: np.ndarray, spec: GridSpec) -> np.ndarray:
    """[N, 25] exact Euclidean distance from each point to each cell (0 inside), cells row-major.

    A cell is an annular sector. Inside its angular span the distance is radial; outside it the
    nearest boundary point lies on one of the two radial edges (an arc's nearest point to a point
    beyond its span is an end point, which both edges contain), so it is a point-segment distance.
    Valid for sectors narrower than 180 degrees, which five sectors of a fov <= 360 deg always are.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    r = np.hypot(pts[:, 0], pts[:, 1])[:, None]
    theta = np.arctan2(pts[:, 1], pts[:, 0])[:, None]
    edges_r = spec.ring_edges
    edges_t = spec.sector_edges_rad
    r0 = np.repeat(edges_r[:-1][None, :], SECTORS, axis=0).reshape(-1)[None, :]
    r1 = np.repeat(edges_r[1:][None, :], SECTORS, axis=0).reshape(-1)[None, :]
    t_hi = np.repeat(edges_t[:-1], RINGS)[None, :]
    t_lo = np.repeat(edges_t[1:], RINGS)[None, :]
    # angle of the point relative to the cell's centre line, wrapped to (-pi, pi]
    centre = 0.5 * (t_hi + t_lo)
    rel = np.angle(np.exp(1j * (theta - centre)))
    half_span = 0.5 * (t_hi - t_lo)
    within = np.abs(rel) <= half_span
    radial = np.maximum(np.maximum(r0 - r, r - r1), 0.0)
    best = np.full(radial.shape, np.inf)
    for edge in (t_hi, t_lo):
        ux, uy = np.cos(edge), np.sin(edge)
        along = np.clip(pts[:, 0:1] * ux + pts[:, 1:2] * uy, r0, r1)
        d = np.hypot(pts[:, 0:1] - along * ux, pts[:, 1:2] - along * uy)
        best = np.minimum(best, d)
    return np.where(within, radial, best)

"""path.png of a run (matplotlib Agg), like the paper's Fig. 6-7 and 10-13: the obstacles, the LiDAR
points the planner saw, the planned splines (thin, faded), the driven path, start and goal with the
goal tolerance, and a title with world, planner, outcome, time and path length. Metres, axes equal."""
import logging

import numpy as np

from smartbsp.files import atomic_path
from twin.world import Circle

log = logging.getLogger(__name__)

OUTCOME_COLORS = {"reached": "tab:green", "collision": "tab:red", "timeout": "tab:orange", "stuck": "tab:purple"}


def plot_run(result, path: str, dpi: int = 130) -> str:
    """Draw `result` (a twin.outcome.RunResult) to `path` (PNG, written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import patches
    from matplotlib.figure import Figure

    world = result.world_data
    traj = result.trajectory
    xmin, ymin, xmax, ymax = world.bounds(0.6)
    xmin, xmax = min(xmin, traj[:, 1].min() - 0.3), max(xmax, traj[:, 1].max() + 0.3)
    ymin, ymax = min(ymin, traj[:, 2].min() - 0.3), max(ymax, traj[:, 2].max() + 0.3)
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-6)
    width = 10.0
    fig = Figure(figsize=(width, min(max(width * aspect + 1.2, 3.5), 12.0)))
    ax = fig.add_subplot(1, 1, 1)
    for o in world.obstacles:
        if isinstance(o, Circle):
            ax.add_patch(patches.Circle(o.center, o.radius, facecolor="0.55", edgecolor="0.25", lw=0.8, zorder=2))
        else:
            ax.add_patch(patches.Polygon(o.outline(), closed=True, facecolor="0.55", edgecolor="0.25", lw=0.8,
                                         zorder=2))
    pts = result.observed_points
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], s=4, c="crimson", alpha=0.8, linewidths=0, zorder=3,
                   label="LiDAR points seen by the planner")
    for i, p in enumerate(result.planned_paths):
        ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=0.6, alpha=0.25, zorder=4,
                label="planned B-splines" if i == 0 else None)
    ax.plot(traj[:, 1], traj[:, 2], color="k", lw=1.8, zorder=5, label="driven path")
    sx, sy, syaw = world.start
    ax.plot(sx, sy, "o", color="tab:blue", ms=7, zorder=6, label="start")
    ax.annotate("", xy=(sx + 0.4 * np.cos(syaw), sy + 0.4 * np.sin(syaw)), xytext=(sx, sy),
                arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.5}, zorder=6)
    gx, gy = world.goal
    ax.add_patch(patches.Circle((gx, gy), world.goal_tolerance, fill=False, ls="--", color="tab:green", lw=1.2,
                                zorder=6))
    ax.plot(gx, gy, "*", color="tab:green", ms=12, zorder=6, label=f"goal (tolerance {world.goal_tolerance:g} m)")
    end = traj[-1]
    color = OUTCOME_COLORS.get(result.outcome, "k")
    ax.plot(end[1], end[2], "X", color=color, ms=9, zorder=7, label=f"end: {result.outcome}")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
    models = f" ({result.models})" if result.planner == "smartbsp" and result.models else ""
    ax.set_title(f"{result.world} | {result.planner}{models}, {result.vehicle}, {result.tracker} | "
                 f"{result.outcome.upper()} in {result.sim_time_s:.1f} s, driven {result.path_length_m:.2f} m, "
                 f"min clearance {result.min_clearance_m:.2f} m, {result.replans} replans", fontsize=9,
                 color=color if result.outcome != "reached" else "k")
    ax.legend(loc="best", fontsize=7, framealpha=0.85, markerscale=1.0)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return path

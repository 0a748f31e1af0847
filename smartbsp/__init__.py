"""SmartBSP: the paper's planner (polar grid, B-spline paths, costs, exact planner), numpy only."""

__version__ = "0.1.0"

"""Replanning A* for maps with moving obstacles (the A* baseline of the seed paper's dynamic
environments).

The planner keeps a path to the goal on the static map plus the movers it currently sees. Each
step it checks the path against the movers' cells: if the next cell is blocked, or any cell of
the remaining path within `lookahead` steps is, it replans with the movers as obstacles. When
no path exists around the movers it waits in place (the movers may clear the way) and replans
next step. This is simple A* replanning rather than D* Lite: on maps of the paper's size one A*
query costs well under a millisecond, so incremental repair would buy nothing measurable.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.astar import astar
from robot_stack.navigation.planners.result import PlanResult, check_connectivity, check_endpoint


class ReplanningAStar:
    """Step-by-step A* that replans around moving obstacles.

    Not thread-safe; one instance per robot/episode. `replans` counts A* queries made.
    """

    def __init__(self, grid: GridMap, goal: Cell, connectivity: int = 8,
                 lookahead: int | None = None) -> None:
        """lookahead: how many upcoming path cells are checked against movers (None = all)."""
        check_connectivity(connectivity)
        check_endpoint(grid, goal, "goal")
        self.grid = grid
        self.goal = goal
        self.connectivity = connectivity
        self.lookahead = lookahead
        self.path: list[Cell] = []  # remaining path, path[0] = the robot's current cell
        self.replans = 0
        self.last: PlanResult | None = None

    def plan(self, current: Cell, movers: NDArray[np.bool_] | None = None) -> PlanResult:
        """Plan from `current` treating mover cells (a (height, width) bool array) as blocked."""
        blocked = None
        if movers is not None:
            blocked = movers.copy()
            blocked[current[1], current[0]] = False  # the robot's own cell is never blocked for itself
        self.replans += 1
        self.last = astar(self.grid, current, self.goal, self.connectivity, extra_blocked=blocked)
        self.path = list(self.last.path)
        return self.last

    def next_cell(self, current: Cell, movers: NDArray[np.bool_] | None = None) -> Cell:
        """The cell to move to next from `current` (== `current` to wait, or at the goal).

        movers: (height, width) bool array of cells occupied by moving obstacles now.
        Raises UserInputError if `current` is outside the map or on a static obstacle.
        """
        check_endpoint(self.grid, current, "current cell")
        if current == self.goal:
            return current
        if not self._path_valid(current, movers):
            self.plan(current, movers)
        if len(self.path) < 2:
            return current  # no way around the movers right now: wait
        self.path.pop(0)
        return self.path[0]

    def _path_valid(self, current: Cell, movers: NDArray[np.bool_] | None) -> bool:
        if len(self.path) < 2 or self.path[0] != current:
            return False  # no plan yet, the last attempt failed, or the robot left the plan
        if movers is None:
            return True
        ahead = self.path[1:] if self.lookahead is None else self.path[1:1 + self.lookahead]
        return not any(movers[y, x] for x, y in ahead)

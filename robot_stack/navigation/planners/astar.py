"""A* and Dijkstra on a 4- or 8-connected grid.

8-connected steps cost √2 on the diagonal and never cut a corner: a diagonal step needs both
orthogonal neighbours free (the MovingAI benchmark convention). The heuristic is octile
(8-connected) or Manhattan (4-connected): admissible and consistent, so the first time the goal
leaves the open list its cost is optimal. Ties are broken deterministically: lower f, then lower
h (deeper along the way to the goal), then lower flat index; the same inputs give the same path.
"""

from __future__ import annotations

from heapq import heappop, heappush

import numpy as np
from numpy.typing import NDArray

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import PaddedGrid
from robot_stack.navigation.planners.result import PlanResult, check_connectivity, check_endpoint

INF = float("inf")


def astar(grid: GridMap, start: Cell, goal: Cell, connectivity: int = 8,
          extra_blocked: NDArray[np.bool_] | None = None) -> PlanResult:
    """Shortest cell path from `start` to `goal` (cost in cells; see module docstring).

    extra_blocked: optional (height, width) bool array of cells to treat as blocked too (moving
    obstacles). Returns `found=False` when the goal is unreachable. Raises UserInputError if
    start or goal is outside the map or blocked, or connectivity is not 4 or 8.
    """
    return _search(grid, start, goal, connectivity, extra_blocked, heuristic=True)


def dijkstra(grid: GridMap, start: Cell, goal: Cell, connectivity: int = 8,
             extra_blocked: NDArray[np.bool_] | None = None) -> PlanResult:
    """As `astar` with a zero heuristic (uniform-cost search): the reference for A*'s optimality."""
    return _search(grid, start, goal, connectivity, extra_blocked, heuristic=False)


def _search(grid: GridMap, start: Cell, goal: Cell, connectivity: int,
            extra_blocked: NDArray[np.bool_] | None, heuristic: bool) -> PlanResult:
    check_connectivity(connectivity)
    check_endpoint(grid, start, "start")
    check_endpoint(grid, goal, "goal")
    pg = PaddedGrid(grid, extra_blocked)
    s, t = pg.index(start), pg.index(goal)
    if not (pg.free[s] and pg.free[t]):  # blocked only by extra_blocked (a mover)
        return PlanResult(found=False)
    free = pg.free
    h = pg.octile_to(goal, connectivity) if heuristic else [0.0] * pg.size
    moves = [(m.offset, m.cost, m.side_a, m.side_b) for m in pg.moves(connectivity)]
    g = [INF] * pg.size
    parent = [-1] * pg.size
    closed = bytearray(pg.size)
    g[s] = 0.0
    heap: list[tuple[float, float, int]] = [(h[s], h[s], s)]
    expanded = 0
    while heap:
        _, _, i = heappop(heap)
        if closed[i]:
            continue  # a stale entry: i was reached more cheaply since it was pushed
        closed[i] = 1
        expanded += 1
        if i == t:
            break
        gi = g[i]
        for off, cost, side_a, side_b in moves:
            j = i + off
            if closed[j] or not free[j]:
                continue
            if side_a and not (free[i + side_a] and free[i + side_b]):
                continue
            ng = gi + cost
            if ng < g[j]:
                g[j] = ng
                parent[j] = i
                hj = h[j]
                heappush(heap, (ng + hj, hj, j))
    if not closed[t]:
        return PlanResult(found=False, expanded=expanded)
    return PlanResult(found=True, path=walk_back(pg, parent, t), cost=g[t], expanded=expanded)


def walk_back(pg: PaddedGrid, parent: list[int], end: int) -> list[Cell]:
    """Cells from the search root to `end` by following parent links."""
    out: list[Cell] = []
    i = end
    while i != -1:
        out.append(pg.cell(i))
        i = parent[i]
    out.reverse()
    return out

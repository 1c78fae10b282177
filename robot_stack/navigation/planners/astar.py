"""A* and Dijkstra on a 4- or 8-connected grid.

8-connected steps cost √2 on the diagonal and never cut a corner: a diagonal step needs both
orthogonal neighbours free (the MovingAI benchmark convention). The heuristic is octile
(8-connected) or Manhattan (4-connected): admissible and consistent, so the first time the goal
leaves the open list its cost is optimal.

Ties are broken deterministically (same inputs, same path): nodes whose f equals the current
minimum f (to 1e-9; distinct path costs a + b√2 differ by far more on any grid this code can
hold) go on a LIFO stack and are expanded before the heap is touched, i.e. depth first along
the goal direction, in the fixed neighbour order E, N, W, S, NE, NW, SW, SE; heap ties fall to
the lower flat index. This "equal-f stack" also saves most heap operations on open maps.

For many queries on one map, `grid_graph.GridGraph` precomputes the neighbour lists once.
"""

from __future__ import annotations

from heapq import heappop, heappush

import numpy as np
from numpy.typing import NDArray

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import PaddedGrid
from robot_stack.navigation.planners.result import SQRT2, PlanResult, check_connectivity, check_endpoint

INF = float("inf")
_R = SQRT2 - 1.0   # octile: max(dx, dy) + (√2 − 1)·min(dx, dy)
_TIE = 1e-9        # f values closer than this are equal (see module docstring)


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
    free, stride = pg.free, pg.stride
    # (offset, cost, side_a, side_b, dx, dy); side offsets are 0 for axis steps
    moves = [(m.offset, m.cost, m.side_a, m.side_b, d[0], d[1])
             for m, d in zip(pg.moves(connectivity), _DELTAS, strict=False)]
    gx, gy = goal[0] + 1, goal[1] + 1
    # max(dx, dy) + r·min(dx, dy) is octile with r = √2 − 1 and Manhattan with r = 1.
    octile, hw, r = connectivity == 8, (1.0 if heuristic else 0.0), (_R if connectivity == 8 else 1.0)
    n = pg.size
    g = [INF] * n
    parent = [-1] * n
    closed = bytearray(n)
    g[s] = 0.0
    heap: list[tuple[float, int]] = []
    stack = [s]
    lim = hw * _h(start[0] - goal[0], start[1] - goal[1], octile) + _TIE
    expanded = 0
    while True:
        if stack:
            i = stack.pop()
        elif heap:
            f, i = heappop(heap)
            lim = f + _TIE
        else:
            break
        if closed[i]:
            continue  # a stale entry: i was reached more cheaply since it was pushed
        closed[i] = 1
        expanded += 1
        if i == t:
            break
        gi = g[i]
        yi, xi = divmod(i, stride)
        for off, cost, side_a, side_b, dx, dy in moves:
            j = i + off
            if not free[j] or (side_a and not (free[i + side_a] and free[i + side_b])):
                continue
            ng = gi + cost
            # No closed check needed: a closed node already holds its optimal g.
            if ng < g[j]:
                g[j] = ng
                parent[j] = i
                hx, hy = xi + dx - gx, yi + dy - gy
                if hx < 0:
                    hx = -hx
                if hy < 0:
                    hy = -hy
                f = ng + hw * (hx + r * hy if hx > hy else hy + r * hx)
                if f <= lim:
                    stack.append(j)
                else:
                    heappush(heap, (f, j))
    if not closed[t]:
        return PlanResult(found=False, expanded=expanded)
    return PlanResult(found=True, path=walk_back(pg, parent, t), cost=g[t], expanded=expanded)


_DELTAS = ((1, 0), (0, 1), (-1, 0), (0, -1), (1, 1), (-1, 1), (-1, -1), (1, -1))  # as PaddedGrid.moves


def _h(dx: int, dy: int, octile: bool) -> float:
    dx, dy = abs(dx), abs(dy)
    if octile:
        return max(dx, dy) + _R * min(dx, dy)
    return float(dx + dy)


def walk_back(pg: PaddedGrid, parent: list[int], end: int) -> list[Cell]:
    """Cells from the search root to `end` by following parent links."""
    out: list[Cell] = []
    stride, i = pg.stride, end
    while i != -1:
        y, x = divmod(i, stride)
        out.append((x - 1, y - 1))
        i = parent[i]
    out.reverse()
    return out

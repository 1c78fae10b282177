"""A* and Dijkstra on a 4- or 8-connected grid.

8-connected steps cost √2 on the diagonal and never cut a corner: a diagonal step needs both
orthogonal neighbours free (the MovingAI benchmark convention). The heuristic is octile
(8-connected) or Manhattan (4-connected): admissible and consistent, so the first time the goal
leaves the open list its cost is optimal.

Ties are broken deterministically (same inputs, same path): nodes whose f equals the current
minimum f (to 1e-9; distinct path costs a + b√2 differ by far more on any grid this code can
hold) go on a LIFO stack and are expanded before the heap is touched, i.e. depth first along
the goal direction, neighbours in compass order from east counter-clockwise; heap ties fall to
the lower flat index. This "equal-f stack" also saves most heap operations on open maps.

8-connected A* expands only canonical successors (`_successor_table`): the neighbours no other
path of equal cost reaches, as in jump point search without the jumps. That prunes about two
thirds of the neighbour checks and changes no cost. Dijkstra expands every neighbour, so it
stays an independent reference for A*'s optimality.

For many queries on one map, `grid_graph.GridGraph` precomputes the neighbour lists once.
"""

from __future__ import annotations

from functools import lru_cache
from heapq import heappop, heappush

import numpy as np
from numpy.typing import NDArray

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import HEADINGS, PaddedGrid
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
    # A* (8-connected) expands canonical successors only (see `_successor_table`); Dijkstra, the
    # independent reference, and 4-connected searches expand every neighbour.
    prune = heuristic and connectivity == 8
    table, sides = _successor_table(stride, connectivity)
    gx, gy = goal[0] + 1, goal[1] + 1
    # max(dx, dy) + r·min(dx, dy) is octile with r = √2 − 1 and Manhattan with r = 1.
    octile, hw, r = connectivity == 8, (1.0 if heuristic else 0.0), (_R if connectivity == 8 else 1.0)
    n = pg.size
    g = [INF] * n
    parent = [-1] * n
    arrive = bytearray([_START]) * n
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
        k = arrive[i]
        cand = table[k]
        if k < _START and not k & 1:  # entered straight: add forced neighbours beside the run
            back, (side1, forced1), (side2, forced2) = sides[k]
            if free[i + side1] and not free[i + side1 - back]:
                cand = cand + forced1
            if free[i + side2] and not free[i + side2 - back]:
                cand = cand + forced2
        for off, cost, side_a, side_b, dx, dy, heading in cand:
            j = i + off
            if not free[j] or (side_a and not (free[i + side_a] and free[i + side_b])):
                continue
            ng = gi + cost
            # No closed check needed: a closed node already holds its optimal g.
            if ng < g[j]:
                g[j] = ng
                parent[j] = i
                if prune:
                    arrive[j] = heading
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


_START = 8  # arrival "heading" of the start cell: every neighbour is a successor
_Move = tuple[int, float, int, int, int, int, int]  # offset, cost, side_a, side_b, dx, dy, heading
_Sides = tuple[int, tuple[int, tuple[_Move, ...]], tuple[int, tuple[_Move, ...]]]


@lru_cache(maxsize=64)
def _successor_table(stride: int, connectivity: int) -> tuple[tuple[tuple[_Move, ...], ...],
                                                               tuple[_Sides, ...]]:
    """Canonical successors per arrival heading (Sturtevant & Rabin 2016, the ordering behind
    jump point search), for the no-corner-cutting 8-connected grid:

    - entered diagonally along (dx, dy): continue along (dx, 0), (0, dy) and (dx, dy);
    - entered straight along d: continue along d; plus, for a side s whose cell is free while
      the cell behind it (s − d) is blocked, along s and d + s ("forced" neighbours): no other
      path of equal cost reaches them;
    - the start (index 8): every neighbour.

    Returns (table, sides): table[k] the fixed successors for arrival heading k, and for a
    straight k, sides[k] = (offset of d, (offset of s1, forced moves), (offset of s2, ...)).
    Every pruned neighbour is reached at no greater cost through the cell's predecessor, so
    A* stays exact (the tests check it against Dijkstra).
    """
    def move(h: int) -> _Move:
        dx, dy = HEADINGS[h]
        diag = bool(dx and dy)
        return (dx + dy * stride, SQRT2 if diag else 1.0, dx if diag else 0, dy * stride if diag else 0,
                dx, dy, h)

    headings = range(0, 8, 1 if connectivity == 8 else 2)
    everything = tuple(move(h) for h in headings)
    table: list[tuple[_Move, ...]] = []
    sides: list[_Sides] = []
    for k in range(8):
        dx, dy = HEADINGS[k]
        if connectivity == 4:
            table.append(everything)
        elif dx and dy:
            table.append((move(HEADINGS.index((dx, 0))), move(HEADINGS.index((0, dy))), move(k)))
        else:
            table.append((move(k),))
        if dx and dy:
            sides.append((0, (0, ()), (0, ())))  # diagonal arrivals have no forced neighbours
            continue
        perp = ((0, 1), (0, -1)) if dx else ((1, 0), (-1, 0))
        forced = [(sx + sy * stride, (move(HEADINGS.index((sx, sy))),
                                      move(HEADINGS.index((dx + sx, dy + sy))))) for sx, sy in perp]
        sides.append((dx + dy * stride, forced[0], forced[1]))
    table.append(everything)
    return tuple(table), tuple(sides)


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

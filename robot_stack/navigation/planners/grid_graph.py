"""A map's neighbour lists built once, for many shortest-path queries on the same map.

`GridGraph(grid).astar(start, goal)` returns the same optimal cost as `astar(grid, start, goal)`
(same moves, heuristic, equal-f LIFO tie-breaking), faster per query: it skips the free-cell and
corner checks, and in 8-connected mode expands only *canonical* successors (Sturtevant & Rabin
2016, the ordering behind jump point search): of the neighbours of a cell entered along
direction d, it keeps those no equal-cost path reaches without it. With corner cutting
forbidden (a diagonal needs both orthogonal neighbours free):

- entered diagonally along (dx, dy): continue along (dx, 0), (0, dy) and (dx, dy);
- entered straight along d: continue along d; and for a side s whose cell is free while the
  cell behind it (s − d) is blocked (a "forced" neighbour), also along s and d + s;
- the start cell: all neighbours.

The path may differ from `astar`'s among equal-cost paths (deterministically). Building is
O(cells) Python work (a few ms per 1,000 cells, ~100 bytes per cell per direction); queries are
reuse work arrays on large maps, so one graph serves one query at a time (not thread-safe);
the map must not change.
"""

from __future__ import annotations

from heapq import heappop, heappush

import numpy as np

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.astar import _TIE, INF, _h
from robot_stack.navigation.planners.layout import HEADINGS, PaddedGrid
from robot_stack.navigation.planners.result import SQRT2, PlanResult, check_connectivity, check_endpoint

# One successor: (flat index j, step cost, padded x_j, padded y_j, heading index of the step).
_Entry = tuple[int, float, int, int, int]
_START = 8  # arrival "direction" of the start cell: every neighbour is a successor
_REUSE_CELLS = 1 << 14  # from this many (padded) cells on, queries reuse their work arrays


class GridGraph:
    """Precomputed successor lists of one map (see module docstring)."""

    def __init__(self, grid: GridMap, connectivity: int = 8) -> None:
        """Raises UserInputError if connectivity is not 4 or 8."""
        check_connectivity(connectivity)
        self.grid = grid
        self.connectivity = connectivity
        pg = PaddedGrid(grid)
        self._pg = pg
        self._buffers: tuple[list[float], list[int], bytearray, bytearray] | None = None
        self._touched: list[int] = []
        free, stride = pg.free, pg.stride
        self._cells = [(i % stride - 1, i // stride - 1) for i in range(pg.size)]
        headings = range(0, 8, 1 if connectivity == 8 else 2)
        # _succ[i][k]: successors of cell i entered along heading k (k = 8 for the start).
        self._succ: list[tuple[tuple[_Entry, ...], ...]] = [()] * pg.size
        for i in np.flatnonzero(pg.free_array).tolist():
            step: dict[int, _Entry] = {}
            for k in headings:
                dx, dy = HEADINGS[k]
                j = i + dx + dy * stride
                if free[j] and (not (dx and dy) or (free[i + dx] and free[i + dy * stride])):
                    step[k] = (j, SQRT2 if dx and dy else 1.0, j % stride, j // stride, k)
            everything = tuple(step[k] for k in headings if k in step)
            if connectivity == 4:
                self._succ[i] = (everything,) * 9
                continue
            rows: list[tuple[_Entry, ...]] = []
            for k in range(8):
                dx, dy = HEADINGS[k]
                if dx and dy:
                    keep = [HEADINGS.index((dx, 0)), HEADINGS.index((0, dy)), k]
                else:
                    keep = [k]
                    for sx, sy in ((0, 1), (0, -1)) if dx else ((1, 0), (-1, 0)):
                        side = i + sx + sy * stride
                        if free[side] and not free[side - dx - dy * stride]:
                            keep += [HEADINGS.index((sx, sy)), HEADINGS.index((dx + sx, dy + sy))]
                rows.append(tuple(step[m] for m in keep if m in step))
            rows.append(everything)
            self._succ[i] = tuple(rows)

    def astar(self, start: Cell, goal: Cell) -> PlanResult:
        """Shortest path as `astar(self.grid, start, goal, self.connectivity)` (same cost).

        Raises UserInputError if start or goal is outside the map or blocked.
        """
        pg = self._pg
        w, h, stride, free = pg.width, pg.height, pg.stride, pg.free
        (sx, sy), (gx, gy) = start, goal
        if not (0 <= sx < w and 0 <= sy < h and 0 <= gx < w and 0 <= gy < h):
            check_endpoint(self.grid, start, "start")  # raises with the message
            check_endpoint(self.grid, goal, "goal")
        s, t = (sy + 1) * stride + sx + 1, (gy + 1) * stride + gx + 1
        if not (free[s] and free[t]):
            check_endpoint(self.grid, start, "start")
            check_endpoint(self.grid, goal, "goal")
        n = pg.size
        # On large maps allocating the per-cell arrays dominates short queries, so they are
        # kept between queries and only the cells a query touched are reset afterwards.
        reuse = n >= _REUSE_CELLS
        if reuse:
            if self._buffers is None:
                self._buffers = ([INF] * n, [-1] * n, bytearray([_START]) * n, bytearray(n))
            g, parent, arrive, closed = self._buffers
        else:
            g, parent, arrive, closed = [INF] * n, [-1] * n, bytearray([_START]) * n, bytearray(n)
        try:
            return self._run(s, t, start, goal, g, parent, arrive, closed)
        finally:
            if reuse:
                for j in self._touched:
                    g[j], parent[j], arrive[j], closed[j] = INF, -1, _START, 0
                self._touched = []

    def _run(self, s: int, t: int, start: Cell, goal: Cell, g: list[float], parent: list[int],
             arrive: bytearray, closed: bytearray) -> PlanResult:
        succ, octile = self._succ, self.connectivity == 8
        r = SQRT2 - 1.0 if octile else 1.0  # max + r·min: octile or Manhattan
        gx, gy = goal[0] + 1, goal[1] + 1  # padded coordinates, as stored in the entries
        g[s] = 0.0
        done = self._touched = [s]  # every cell whose g is set, for the reset (even on an exception)
        heap: list[tuple[float, int]] = []
        stack = [s]
        push, pop = stack.append, stack.pop
        lim = _h(start[0] - goal[0], start[1] - goal[1], octile) + _TIE
        expanded = 0
        while True:
            if stack:
                i = pop()
            elif heap:
                f, i = heappop(heap)
                lim = f + _TIE
            else:
                break
            if closed[i]:
                continue
            closed[i] = 1
            expanded += 1
            if i == t:
                break
            gi = g[i]
            for j, cost, hx, hy, k in succ[i][arrive[i]]:
                ng = gi + cost
                if ng < g[j]:
                    if parent[j] < 0:
                        done.append(j)
                    g[j] = ng
                    parent[j] = i
                    arrive[j] = k
                    hx -= gx
                    hy -= gy
                    if hx < 0:
                        hx = -hx
                    if hy < 0:
                        hy = -hy
                    f = ng + (hx + r * hy if hx > hy else hy + r * hx)
                    if f <= lim:
                        push(j)
                    else:
                        heappush(heap, (f, j))
        if not closed[t]:
            return PlanResult(found=False, expanded=expanded)
        cells, path, i = self._cells, [], t
        while i != -1:
            path.append(cells[i])
            i = parent[i]
        path.reverse()
        return PlanResult(found=True, path=path, cost=g[t], expanded=expanded)

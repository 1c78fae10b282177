"""The A* search loop over a map's neighbour codes, and `GridGraph`: one map, many queries.

A map is reduced to one byte per (padded) cell: which of its 8 neighbours are free
(`layout.neighbour_codes`). Everything else a cell's expansion needs, the legal steps under the
no-corner-cutting rule *and* the canonical-successor pruning, is a function of that byte and
of the heading the cell was entered along, so it is precomputed once per map width in a
9 × 256 table of step tuples (`_successor_rows`). The search loop then does one table lookup
per expanded cell and touches no per-cell Python objects besides its own work arrays, which
keeps it fast even when the map's data are cold in the CPU caches.

Canonical successors (Sturtevant & Rabin 2016, the ordering behind jump point search), for the
8-connected grid without corner cutting (a diagonal step needs both orthogonal neighbours free):

- entered diagonally along (dx, dy): continue along (dx, 0), (0, dy) and (dx, dy);
- entered straight along d: continue along d; and for a side s whose cell is free while the
  cell behind it (s − d) is blocked (a "forced" neighbour), also along s and d + s;
- the start cell: every neighbour.

Every pruned neighbour is reached at no greater cost through the cell's predecessor, so costs
are unchanged (the tests compare with the unpruned Dijkstra). 4-connected search expands all.

Costs are exact integers: a path of a axis steps and b diagonals costs a·S + b·D with S = 2^k
and D = ⌊√2·S⌋. Two such sums order exactly as the real costs a + b√2 whenever S > 2.5·N² for
N the most steps either has (|p + q√2| ≥ 1/(|p| + √2|q|) for integers p, q not both 0), so k
is picked from the map size; equal real costs give equal integers, so f ties are exact. The
octile heuristic is the integer cost of the obstacle-free octile path, hence still consistent.
An open-list entry is one int, f << bits | cell, so the heap compares ints, not tuples.

Ties are broken deterministically (same inputs, same path): cells whose f equals the current
minimum f go on a LIFO stack that is drained before the heap is touched (depth first towards
the goal, successors in the table's order); heap ties fall to the lower flat index. The equal-f
stack also saves most heap operations on open maps.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache
from heapq import heappop, heappush

import numpy as np

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import HEADINGS, neighbour_bit, neighbour_codes
from robot_stack.navigation.planners.result import SQRT2, PlanResult, check_connectivity, check_endpoint

# One step: (flat offset, integer cost, dx, dy, heading index).
_Step = tuple[int, int, int, int, int]
_START = 8                # arrival "heading" of the start cell: every neighbour is a successor
_FAR = 1 << 256           # g of an unreached cell: above any integer path cost
_REUSE_CELLS = 1 << 14    # from this many (padded) cells on, queries reuse their work arrays


class MapSearch:
    """Integer-cost A* over one occupancy array (see module docstring).

    Built in O(cells) numpy work (tens of µs on 30×30, ~1 ms on 512×512); the array must not
    change afterwards. Large maps keep their work arrays between queries (reset after each,
    even on an exception); a query that finds them in use by another thread allocates its own.
    """

    def __init__(self, occupied: bytes, height: int, width: int, connectivity: int) -> None:
        """occupied: the (height, width) bool occupancy as row-major bytes (`ndarray.tobytes()`)."""
        # Cells are indexed y·width + x: the neighbour codes say which steps stay on the map.
        self.width, self.height, self.stride = width, height, width
        self.size = n = width * height
        self._codes = neighbour_codes(occupied, height, width)
        # Exactness needs S > 2.5·N² with N ≥ the steps of any path or heuristic (module docstring).
        k = 2 * (n + width + height).bit_length() + 2
        self._scale = 1 << k
        self._diag = math.isqrt(2 << (2 * k))  # ⌊√2·2^k⌋
        self._rows = _successor_rows(self.stride, connectivity, k)
        self._back = [dx + dy * width for dx, dy in HEADINGS]  # flat offset per heading
        self._buffers: tuple[list[int], bytearray] | None = None
        self._lock = threading.Lock()

    def search(self, start: Cell, goal: Cell) -> PlanResult:
        """A* from `start` to `goal`, both in-map free cells (the caller checks). Blocking, pure CPU."""
        stride, n = self.stride, self.size
        s, t = start[1] * stride + start[0], goal[1] * stride + goal[0]
        if n < _REUSE_CELLS or not self._lock.acquire(blocking=False):
            return self._run(s, t, [_FAR] * n, bytearray(n), bytearray(n), False)
        try:
            if self._buffers is None:
                self._buffers = ([_FAR] * n, bytearray(n))
            # g must be clean (reset after each query); arrival is written before it is read.
            g, arrive = self._buffers
            return self._run(s, t, g, arrive, bytearray(n), True)
        finally:
            self._lock.release()

    def _run(self, s: int, t: int, g: list[int], arrive: bytearray, closed: bytearray,
             reset: bool) -> PlanResult:
        rows, codes, stride = self._rows, self._codes, self.stride
        S, R = self._scale, self._diag - self._scale
        gy, gx = divmod(t, stride)
        sy, sx = divmod(s, stride)
        hx, hy = abs(sx - gx), abs(sy - gy)
        lim = hx * S + hy * R if hx > hy else hy * S + hx * R  # the current minimum f
        g[s] = 0
        arrive[s] = _START
        # The open list: one LIFO list of cells per f value, and a heap of the f values. The
        # list of the current minimum f (`stack`) is drained first.
        stack = [s]
        push, pop = stack.append, stack.pop
        buckets: dict[int, list[int]] = {}
        levels: list[int] = []
        expanded = 0
        try:
            while True:
                if stack:
                    i = pop()
                elif levels:
                    lim = heappop(levels)
                    stack = buckets.pop(lim)
                    push, pop = stack.append, stack.pop
                    i = pop()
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
                xi -= gx
                yi -= gy
                for off, cost, dx, dy, k in rows[arrive[i] << 8 | codes[i]]:
                    j = i + off
                    ng = gi + cost
                    # No closed check needed: a closed cell already holds its optimal g.
                    if ng < g[j]:
                        g[j] = ng
                        arrive[j] = k  # also the parent link: j came from j - offset(k)
                        hx = xi + dx
                        hy = yi + dy
                        if hx < 0:
                            hx = -hx
                        if hy < 0:
                            hy = -hy
                        f = ng + (hx * S + hy * R if hx > hy else hy * S + hx * R)
                        if f == lim:  # f ≥ lim always (consistent heuristic): a tie
                            push(j)
                        else:
                            level = buckets.get(f)
                            if level is None:
                                buckets[f] = [j]
                                heappush(levels, f)
                            else:
                                level.append(j)
            if not closed[t]:
                return PlanResult(found=False, expanded=expanded)
            back = self._back
            path, i = [], t
            while i != s:
                y, x = divmod(i, stride)
                path.append((x, y))
                i -= back[arrive[i]]
            path.append((sx, sy))
            path.reverse()
            # g[t] = a·S + b·D = L·S + b·(D − S) for L = a + b steps: recover b, the diagonals.
            steps = len(path) - 1
            diagonals = (g[t] - steps * S) // R
            return PlanResult(found=True, path=path, cost=(steps - diagonals) + diagonals * SQRT2,
                              expanded=expanded)
        finally:
            if reset:
                # Every cell with a g is expanded (closed) or still waits on the heap or stack.
                for i in np.flatnonzero(np.frombuffer(closed, dtype=np.uint8)).tolist():
                    g[i] = _FAR
                for i in stack:
                    g[i] = _FAR
                for level in buckets.values():
                    for i in level:
                        g[i] = _FAR


class GridGraph:
    """One map prepared for many A* queries (see module docstring); `astar()` caches these too.

    The map must not change afterwards. Thread-safe (queries that overlap allocate their own
    work arrays).
    """

    def __init__(self, grid: GridMap, connectivity: int = 8) -> None:
        """Raises UserInputError if connectivity is not 4 or 8."""
        check_connectivity(connectivity)
        self.grid = grid
        self.connectivity = connectivity
        h, w = grid.occupied.shape
        self._search = MapSearch(grid.occupied.tobytes(), h, w, connectivity)

    def astar(self, start: Cell, goal: Cell) -> PlanResult:
        """Shortest path as `astar(self.grid, start, goal, self.connectivity)` (same cost and path).

        Blocking, pure CPU. Raises UserInputError if start or goal is outside the map or blocked.
        """
        occ = self.grid.occupied
        (sx, sy), (gx, gy) = start, goal
        h, w = occ.shape
        if not (0 <= sx < w and 0 <= sy < h and 0 <= gx < w and 0 <= gy < h) or occ[sy, sx] or occ[gy, gx]:
            check_endpoint(self.grid, start, "start")  # raises with the message
            check_endpoint(self.grid, goal, "goal")
        return self._search.search(start, goal)


@lru_cache(maxsize=32)
def _successor_rows(stride: int, connectivity: int, k: int) -> list[tuple[_Step, ...]]:
    """rows[arrival << 8 | code]: the steps to take from a cell entered along heading `arrival`
    (8 for the start) whose neighbours are free as in `code`: legal steps only (target free,
    no corner cut), canonical successors only in 8-connected mode. Costs scaled by 2^k."""
    scale = 1 << k
    diag = math.isqrt(2 << (2 * k))
    steps = [(dx + dy * stride, diag if dx and dy else scale, dx, dy, h)
             for h, (dx, dy) in enumerate(HEADINGS)]
    by_headings: dict[tuple[int, ...], tuple[_Step, ...]] = {}
    rows: list[tuple[_Step, ...]] = []
    for hs in _heading_rows(connectivity):
        row = by_headings.get(hs)
        if row is None:
            row = by_headings[hs] = tuple(steps[h] for h in hs)
        rows.append(row)
    return rows


@lru_cache(maxsize=2)
def _heading_rows(connectivity: int) -> tuple[tuple[int, ...], ...]:
    """As `_successor_rows`, as heading indices (independent of the map width)."""
    def free(code: int, dx: int, dy: int) -> bool:
        return bool(code >> neighbour_bit(dx, dy) & 1)

    def legal(code: int, h: int) -> bool:
        dx, dy = HEADINGS[h]
        return free(code, dx, dy) and (not (dx and dy) or (free(code, dx, 0) and free(code, 0, dy)))

    everything = range(0, 8, 1 if connectivity == 8 else 2)
    out: list[tuple[int, ...]] = []
    for arrival in range(9):
        for code in range(256):
            if arrival == _START or connectivity == 4:
                cand = list(everything)
            else:
                dx, dy = HEADINGS[arrival]
                if dx and dy:
                    cand = [HEADINGS.index((dx, 0)), HEADINGS.index((0, dy)), arrival]
                else:
                    cand = [arrival]
                    for sx, sy in ((0, 1), (0, -1)) if dx else ((1, 0), (-1, 0)):
                        if free(code, sx, sy) and not free(code, sx - dx, sy - dy):  # forced
                            cand += [HEADINGS.index((sx, sy)), HEADINGS.index((dx + sx, dy + sy))]
            out.append(tuple(h for h in cand if legal(code, h)))
    return tuple(out)

"""The A* search over a map's neighbour codes (`MapSearch`), and `GridGraph`: one map, many queries.

A map is reduced to one byte per cell: which of its 8 neighbours are free
(`layout.neighbour_codes`, a few big-int or numpy operations). Everything else a cell's
expansion needs, the legal steps under the no-corner-cutting rule *and* the canonical-successor
pruning, is a function of that byte and of the heading the cell was entered along, so it is
precomputed once per map width in a 9 × 256 table of step tuples (`layout.successor_rows`).
The loop does one table lookup per expanded cell; on maps up to about 180×180 the heuristic is
one more lookup (`layout.octile_table`, shared by all maps of a size). The arrival heading is
also the parent link, so the work arrays are g and one byte per cell: that heading, plus a
closed flag (bit 4).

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
The reported cost is recomputed from the step counts as a float, a + b·√2.

The open list is one LIFO list of cells per f value plus a heap of the distinct f values
(a few thousand distinct values against tens of thousands of entries on 512×512): pushing is
a list append, and the heap is touched once per f level. Ties are broken deterministically
(same inputs, same path): among equal f, last in first out, i.e. depth first towards the goal,
successors in the table's order (compass order from east, counter-clockwise, pruned).
"""

from __future__ import annotations

import math
from functools import lru_cache
from heapq import heappop, heappush

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import (
    START,
    Step,
    heading_offsets,
    neighbour_codes,
    octile_table,
    successor_rows,
)
from robot_stack.navigation.planners.result import SQRT2, PlanResult, check_connectivity, check_endpoint

_Found = tuple[list[int], list[int], dict[int, list[int]]]  # expanded cells, open cells
_Work = tuple[list[int], bytearray]  # g, and arrival heading | _CLOSED per cell
_CLOSED = 16  # the closed flag in a cell's arrival-heading byte (headings are 0–8)
INF = float("inf")
_FAR = 1 << 256            # g of an unreached cell: above any integer path cost
_POOL: dict[int, _Work] = {}  # clean work arrays by map size (cells), free for the taking
_POOL_SIZES = 4
_POOL_MAX_CELLS = 1 << 22  # larger maps' work arrays are not kept (~40 MB)
_TABLE_ENTRIES = 1 << 17   # up to this octile-table size (about 180×180 maps), look h up


class MapSearch:
    """Integer-cost A* over one occupancy array (see module docstring).

    Built in O(cells) work in C (about 5–10 µs on 30×30, 1–2 ms on 512×512); the map must not
    change afterwards. Queries take their work arrays from a pool shared by all maps of one
    size and reset them after use, so concurrent queries (threads) each get their own.
    """

    def __init__(self, occupied: bytes, height: int, width: int, connectivity: int) -> None:
        """occupied: the (height, width) bool occupancy as row-major bytes (`ndarray.tobytes()`)."""
        # Cells are indexed y·width + x: the neighbour codes say which steps stay on the map.
        self.width, self.height, self.occupied = width, height, occupied
        self.size = width * height
        self._codes = neighbour_codes(occupied, height, width)
        self._table = (2 * height + 1) * (2 * width + 1) <= _TABLE_ENTRIES
        self._scale, self._diag, self._rows, self._back, self._octile = _shape_tables(
            height, width, connectivity, self._table)

    def search(self, start: Cell, goal: Cell) -> PlanResult:
        """A* from `start` to `goal`, both in-map free cells (the caller checks). Blocking, pure CPU."""
        w, n = self.width, self.size
        s, t = start[1] * w + start[0], goal[1] * w + goal[0]
        run = self._run_table if self._table else self._run
        # Work arrays come clean from a pool shared by all maps of this size (taking them out
        # makes them this thread's): no n-element arrays to allocate and fill per query (2 MB
        # for g on 512×512), also for one-shot `astar()` calls on maps never seen before.
        work = _POOL.pop(n, None)
        if work is None:
            work = ([_FAR] * n, bytearray(n))
        g, arrive = work
        # On an exception the arrays are dropped: which cells the search touched is unknown.
        order, stack, buckets = run(s, t, g, arrive)
        result = self._result(s, t, g, arrive, order)
        for i in order:  # every cell with a g was expanded or is still open: reset exactly those
            g[i] = _FAR
            arrive[i] = 0
        for level in (stack, *buckets.values()):
            for i in level:
                g[i] = _FAR
        if n <= _POOL_MAX_CELLS:
            if n not in _POOL and len(_POOL) >= _POOL_SIZES:
                sizes = list(_POOL)  # a snapshot: iterating the dict itself could race another thread
                if sizes:
                    _POOL.pop(sizes[0], None)  # the size pooled longest ago
            _POOL[n] = work
        return result

    def _result(self, s: int, t: int, g: list[int], arrive: bytearray, order: list[int]) -> PlanResult:
        """order: the cells expanded; the goal t is the last one when it was reached."""
        if not order or order[-1] != t:
            return PlanResult(False, [], INF, len(order))
        w, back, path, i = self.width, self._back, [], t
        while i != s:
            path.append((i % w, i // w))
            i -= back[arrive[i] & 15]  # the arrival heading is the parent link
        path.append((s % w, s // w))
        path.reverse()
        # g[t] = a·S + b·D = L·S + b·(D − S) for L = a + b steps: recover b, the diagonals.
        steps, scale = len(path) - 1, self._scale
        diagonals = (g[t] - steps * scale) // (self._diag - scale)
        # Positional: a keyword call into the dataclass __init__ costs ~4 µs more when the CPU
        # caches are cold (as after another planner ran), a tenth of a 30×30 query.
        return PlanResult(True, path, (steps - diagonals) + diagonals * SQRT2, len(order))

    # The two loops below differ only in how f's heuristic term is found: looked up in the
    # octile table (small maps), or computed from |dx|, |dy| (large maps, where the table would
    # be too big). Both return the cells expanded in order (the goal last if it was reached)
    # and the open list (the cells still in it): the caller resets exactly those cells.

    def _run_table(self, s: int, t: int, g: list[int], arrive: bytearray) -> _Found:
        rows, codes, w, done = self._rows, self._codes, self.width, _CLOSED
        table, centre = self._octile
        # Cell i's table position is i + (i // w)·(w + 1) (rows of 2w + 1): arithmetic, not a
        # lookup, which is slower warm but touches less memory when the caches are cold.
        w1 = w + 1
        c0 = centre - (t + t // w * w1)  # table[i + i // w * w1 + c0] = h(i)
        lim = table[s + s // w * w1 + c0]  # the current minimum f
        g[s] = 0
        arrive[s] = START
        # The open list: one LIFO list of cells per f value, and a heap of those f values.
        # The list of the current minimum f (`stack`) is drained first.
        stack = [s]
        push, pop = stack.append, stack.pop
        buckets: dict[int, list[int]] = {}
        levels: list[int] = []
        order: list[int] = []
        expand = order.append
        while True:
            if stack:
                i = pop()
            elif levels:
                lim = heappop(levels)
                stack = buckets.pop(lim)
                push, pop = stack.append, stack.pop
                i = pop()
            else:
                return order, stack, buckets
            a = arrive[i]
            if a & done:
                continue  # a stale entry: i was reached more cheaply since it was pushed
            arrive[i] = a | done
            expand(i)
            if i == t:
                return order, stack, buckets
            gi = g[i]
            base = i + i // w * w1 + c0
            for off, cost, dh, k in rows[a << 8 | codes[i]]:
                j = i + off
                ng = gi + cost
                # No closed check needed: a closed cell already holds its optimal g (and heading).
                if ng < g[j]:
                    g[j] = ng
                    arrive[j] = k  # also the parent link: j came from j - offset(k)
                    f = ng + table[base + dh]
                    if f == lim:  # f ≥ lim always (consistent heuristic): a tie
                        push(j)
                    else:
                        level = buckets.get(f)
                        if level is None:
                            buckets[f] = [j]
                            heappush(levels, f)
                        else:
                            level.append(j)

    def _run(self, s: int, t: int, g: list[int], arrive: bytearray) -> _Found:
        rows, codes, w, done = self._rows, self._codes, self.width, _CLOSED
        S, R = self._scale, self._diag - self._scale
        gy, gx = divmod(t, w)
        hx, hy = abs(s % w - gx), abs(s // w - gy)
        lim = hx * S + hy * R if hx > hy else hy * S + hx * R  # the current minimum f
        g[s] = 0
        arrive[s] = START
        stack = [s]  # the open list as in _run_table
        push, pop = stack.append, stack.pop
        buckets: dict[int, list[int]] = {}
        levels: list[int] = []
        order: list[int] = []
        expand = order.append
        while True:
            if stack:
                i = pop()
            elif levels:
                lim = heappop(levels)
                stack = buckets.pop(lim)
                push, pop = stack.append, stack.pop
                i = pop()
            else:
                return order, stack, buckets
            a = arrive[i]
            if a & done:
                continue
            arrive[i] = a | done
            expand(i)
            if i == t:
                return order, stack, buckets
            gi = g[i]
            yi, xi = divmod(i, w)
            xi -= gx
            yi -= gy
            for off, cost, dx, dy, k in rows[a << 8 | codes[i]]:
                j = i + off
                ng = gi + cost
                if ng < g[j]:
                    g[j] = ng
                    arrive[j] = k
                    hx = xi + dx
                    hy = yi + dy
                    if hx < 0:
                        hx = -hx
                    if hy < 0:
                        hy = -hy
                    f = ng + (hx * S + hy * R if hx > hy else hy * S + hx * R)
                    if f == lim:
                        push(j)
                    else:
                        level = buckets.get(f)
                        if level is None:
                            buckets[f] = [j]
                            heappush(levels, f)
                        else:
                            level.append(j)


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
        ms = self._search
        (sx, sy), (gx, gy) = start, goal
        w, h, occ = ms.width, ms.height, ms.occupied
        inside = 0 <= sx < w and 0 <= sy < h and 0 <= gx < w and 0 <= gy < h
        if not inside or occ[sy * w + sx] or occ[gy * w + gx]:
            check_endpoint(self.grid, start, "start")  # raises with the message
            check_endpoint(self.grid, goal, "goal")
        return ms.search(start, goal)


@lru_cache(maxsize=16)
def _shape_tables(height: int, width: int, connectivity: int, table: bool) -> tuple[
        int, int, list[tuple[Step, ...]], list[int], tuple[list[int], int]]:
    """What `MapSearch` needs besides the neighbour codes, shared by all maps of one shape:
    the cost scale S = 2^k, D = ⌊√2·S⌋, the step table, the offset per heading, and the
    octile table (empty when `table` is false)."""
    # Exactness needs S > 2.5·N² with N ≥ the steps of any path or heuristic (module docstring).
    k = 2 * (width * height + width + height).bit_length() + 2
    octile = octile_table(height, width, k, connectivity) if table else ([], 0)
    rows = successor_rows(width, connectivity, k, 2 * width + 1 if table else 0)
    return 1 << k, math.isqrt(2 << (2 * k)), rows, heading_offsets(width), octile

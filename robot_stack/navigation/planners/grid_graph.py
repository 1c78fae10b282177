"""The A* search over a map's neighbour codes (`MapSearch`), and `GridGraph`: one map, many queries.

A map is reduced to one byte per cell: which of its 8 neighbours are free
(`layout.neighbour_codes`, a few big-int or numpy operations). Everything else a cell's
expansion needs, the legal steps under the no-corner-cutting rule *and* the canonical-successor
pruning, is a function of that byte and of the heading the cell was entered along, so it is
precomputed once per map width in a 9 × 256 table of step tuples (`layout.successor_rows`).
The loop does one table lookup per expanded cell; on maps up to about 180×180 the heuristic is
one more lookup (`layout.octile_table`, shared by all maps of a size). The arrival heading is
also the parent link, so the work arrays are g and the arrival heading per cell; a closed cell
is marked in one of them (see the two loops below).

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

Two loops run that search; they differ in how numbers are held, not in what they expand:

- Maps up to about 180×180 (`_search_small`): the integers are held as floats. Every g and f
  stays below 2^53 there (checked per map shape), where float sums of integers are exact, so
  nothing is rounded; float arithmetic and comparisons are the ones CPython's interpreter
  specialises (an unreached cell's g is `inf`, a one-word float, where the integer loop needs a
  many-digit sentinel that deoptimises every comparison). Each query offsets all its g and f
  by a base below every value the pooled work arrays hold from earlier queries, so those read
  as unreached and the arrays are never reset; a closed cell's g is base − 1, so closing a
  cell and testing for it are one store and one comparison. The arrival headings are a list
  of `heading << 8` (the step-table row offset, no shift per expansion); the path is walked
  back from them, counting diagonals. Cells are indexed y·W + x with W = 2·width − 1
  (`layout.wide_stride`): then cell i − goal t identifies (dx, dy), so the octile table is
  indexed by i − t directly and a step's table offset is its flat offset (no index
  arithmetic per expansion). Together ~30 % faster per 30×30 query than the integer loop,
  with the same expansions and paths.
- Larger maps (`_search_large`): Python ints, a bytearray of headings, the heuristic computed
  from |dx|, |dy| (a lookup table would be too big).

The open list is one LIFO list of cells per f value plus a heap of the distinct f values
(a few thousand distinct values against tens of thousands of entries on 512×512): pushing is
a list append, and the heap is touched once per f level. Ties are broken deterministically
(same inputs, same path): among equal f, last in first out, i.e. depth first towards the goal,
successors in the table's order (compass order from east, counter-clockwise, pruned). The
small-map loop carries the last equal-f successor straight into the next iteration instead of
pushing and popping it: the same order, two calls fewer per expansion.
"""

from __future__ import annotations

import math
from functools import lru_cache
from heapq import heappop, heappush
from typing import NamedTuple, TypeVar

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import (
    HEADINGS,
    START,
    Step,
    heading_offsets,
    neighbour_codes,
    octile_table,
    successor_rows,
    wide_stride,
    widen,
)
from robot_stack.navigation.planners.result import SQRT2, PlanResult, check_connectivity, check_endpoint

INF = float("inf")
_CLOSED = 16  # the large-map loop: closed flag in a cell's arrival-heading byte (headings 0–8)
_FAR = 1 << 256  # the large-map loop: g of an unreached cell, above any integer path cost
# Work arrays by map size (cells): the small loop's (g, arrival, base), the large loop's (g, arrival).
_SMALL_POOL: dict[int, tuple[list[float], list[int], float]] = {}
_LARGE_POOL: dict[int, tuple[list[int], bytearray]] = {}
_POOL_SIZES = 4  # sizes kept per pool
_W = TypeVar("_W")
_POOL_MAX_CELLS = 1 << 22  # larger maps' work arrays are not kept (~40 MB)
_TABLE_ENTRIES = 1 << 17  # up to this octile-table size (about 180×180 maps), the small-map loop
_EXACT_FLOAT = float(1 << 53)  # integers below this in magnitude add and compare exactly as floats


class MapSearch:
    """Integer-cost A* over one occupancy array (see module docstring).

    Built in O(cells) work in C (about 5–10 µs on 30×30, 1–2 ms on 512×512); the map must not
    change afterwards. Queries take their work arrays out of a pool shared by all maps of one
    size (and put them back after use), so concurrent queries (threads) each get their own.
    """

    def __init__(self, occupied: bytes, height: int, width: int, connectivity: int) -> None:
        """occupied: the (height, width) bool occupancy as row-major bytes (`ndarray.tobytes()`)."""
        # Cells are indexed y·width + x: the neighbour codes say which steps stay on the map.
        self.width, self.height, self.occupied = width, height, occupied
        self.size = width * height
        self._codes = neighbour_codes(occupied, height, width)
        small = (2 * height - 1) * wide_stride(width) <= _TABLE_ENTRIES
        self._tables = _shape_tables(height, width, connectivity, small)
        self._small = self._tables.small  # False where floats would not be exact
        if self._small:  # the small-map loop indexes cells y·W + x (layout.wide_stride)
            self._codes = widen(self._codes, height, width)

    def search(self, start: Cell, goal: Cell) -> PlanResult:
        """A* from `start` to `goal`, both in-map free cells (the caller checks). Blocking, pure CPU."""
        return (self._search_small if self._small else self._search_large)(start, goal)

    def _search_small(self, start: Cell, goal: Cell) -> PlanResult:
        tb = self._tables
        w = tb.stride  # W = 2·width − 1: cell i − cell t gives (dx, dy), the octile-table index
        n = self.height * w
        (sx, sy), (gx, gy) = start, goal
        s, t = sy * w + sx, gy * w + gx
        # Work arrays come from a pool shared by all maps of this size (taking them out makes
        # them this thread's): no n-element arrays to allocate, fill and free per query, also
        # for one-shot `astar()` calls on maps never seen before. They are never reset: every
        # g of a query is offset by a base below everything the arrays hold from earlier
        # queries (which thereby read as unreached), and the base drops by more than a query's
        # span each time (see `_Tables.span`). On an exception they are dropped.
        work = _SMALL_POOL.pop(n, None)
        if work is not None and work[2] - tb.span - 2.0 > -_EXACT_FLOAT:
            g, arrive, base = work
            base -= tb.span + 2.0
        else:  # new arrays, or the base would leave the exact range: start afresh at the top
            g, arrive, base = [INF] * n, [0] * n, _EXACT_FLOAT - 1.0 - tb.span
        rows, codes, table, shut = tb.rows, self._codes, tb.octile, base - 1.0
        c0 = tb.centre - t  # table[i + c0] = h(i)
        lim = base + table[s + c0]  # the current minimum f
        g[s] = base
        arrive[s] = START << 8
        # The open list: one LIFO list of cells per f value, and a heap of those f values.
        # The list of the current minimum f (`stack`) is drained first.
        stack: list[int] = []
        push, pop = stack.append, stack.pop
        buckets: dict[float, list[int]] = {}
        levels: list[float] = []
        expanded = 0
        i = s
        while True:
            gi = g[i]
            if gi > shut:  # else closed: a stale entry, i was reached more cheaply since it was pushed
                g[i] = shut  # closed: below any g of this query, so no successor test reopens it
                expanded += 1
                if i == t:
                    break
                a = arrive[i]
                tie = -1  # the last successor with f = lim: expanded next, as if pushed and popped
                for off, cost, k in rows[a + codes[i]]:
                    j = i + off
                    ng = gi + cost
                    if ng < g[j]:  # always for a cell unreached in this query, never for a closed one
                        g[j] = ng
                        arrive[j] = k  # also the parent link: j came from j - offset(k)
                        f = ng + table[j + c0]
                        if f == lim:  # f ≥ lim always (consistent heuristic): a tie
                            if tie >= 0:
                                push(tie)
                            tie = j
                        else:
                            level = buckets.get(f)
                            if level is None:
                                buckets[f] = [j]
                                heappush(levels, f)
                            else:
                                level.append(j)
                if tie >= 0:
                    i = tie
                    continue
            if stack:
                i = pop()
            elif levels:
                lim = heappop(levels)
                stack = buckets.pop(lim)
                push, pop = stack.append, stack.pop
                i = pop()
            else:
                break
        if i == t:
            # Walk the arrival headings back to the start, counting diagonals for the cost.
            back, path, x, y, diagonals = tb.back_steps, [], gx, gy, 0
            while i != s:
                path.append((x, y))
                off, dx, dy, diagonal = back[arrive[i]]
                i -= off
                x -= dx
                y -= dy
                diagonals += diagonal
            path.append(start)
            path.reverse()
            steps = len(path) - 1
            result = PlanResult(True, path, (steps - diagonals) + diagonals * SQRT2, expanded)
        else:
            result = PlanResult(False, [], INF, expanded)
        _give_back(_SMALL_POOL, n, (g, arrive, base))
        return result

    def _search_large(self, start: Cell, goal: Cell) -> PlanResult:
        w, n, tb = self.width, self.size, self._tables
        s, t = start[1] * w + start[0], goal[1] * w + goal[0]
        work = _LARGE_POOL.pop(n, None)  # as in _search_small, but reset after each query
        g, arrive = work if work is not None else ([_FAR] * n, bytearray(n))
        rows, codes, done = tb.rows, self._codes, _CLOSED
        S, R = tb.scale, tb.diag - tb.scale
        gy, gx = divmod(t, w)
        hx, hy = abs(s % w - gx), abs(s // w - gy)
        lim = hx * S + hy * R if hx > hy else hy * S + hx * R  # the current minimum f
        g[s] = 0
        arrive[s] = START
        stack = [s]  # the open list as in _search_small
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
                break
            a = arrive[i]
            if a & done:
                continue
            arrive[i] = a | done
            expand(i)
            if i == t:
                break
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
        if order and order[-1] == t:
            back, path, i = tb.back, [], t
            while i != s:
                path.append((i % w, i // w))
                i -= back[arrive[i] & 15]
            path.append(start)
            path.reverse()
            # g[t] = a·S + b·D = L·S + b·(D − S) for L = a + b steps: recover b, the diagonals.
            steps = len(path) - 1
            diagonals = (g[t] - steps * S) // R
            # Positional: a keyword call into the dataclass __init__ costs ~4 µs more when the CPU
            # caches are cold (as after another planner ran), a tenth of a 30×30 query.
            result = PlanResult(True, path, (steps - diagonals) + diagonals * SQRT2, len(order))
        else:
            result = PlanResult(False, [], INF, len(order))
        for i in order:
            g[i] = _FAR
            arrive[i] = 0
        for level in (stack, *buckets.values()):
            for i in level:
                g[i] = _FAR
        _give_back(_LARGE_POOL, n, (g, arrive))
        return result


def _give_back(pool: dict[int, _W], n: int, work: _W) -> None:
    """Return work arrays to `pool`, dropping the size pooled longest ago if it is full."""
    if n > _POOL_MAX_CELLS:
        return
    if n not in pool and len(pool) >= _POOL_SIZES:
        sizes = list(pool)  # a snapshot: iterating the dict itself could race another thread
        if sizes:
            pool.pop(sizes[0], None)
    pool[n] = work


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


class _Tables(NamedTuple):
    """What `MapSearch` needs besides the neighbour codes, shared by all maps of one shape."""

    small: bool  # the small-map loop (floats) runs: the octile table fits and floats are exact
    scale: int  # S = 2^k, the cost of an axis step
    diag: int  # D = ⌊√2·S⌋, of a diagonal step
    stride: int  # cells are indexed y·stride + x: the width, or `wide_stride` in the small loop
    rows: list[tuple[Step, ...]]  # the step table, in the form of the loop that runs
    back: list[int]  # the large loop: flat offset of a step along each heading
    back_steps: dict[int, tuple[int, int, int, int]]  # the small loop: heading << 8 to the
    # step's (flat offset, dx, dy, 1 if diagonal)
    octile: list[float]  # the small-map loop: the heuristic table (else empty) ...
    centre: int  # ... and its centre
    span: float  # the small-map loop: above any g or f of a query (before its base offset)


@lru_cache(maxsize=16)
def _shape_tables(height: int, width: int, connectivity: int, small: bool) -> _Tables:
    # Exactness needs S > 2.5·N² with N ≥ the steps of any path or heuristic (module docstring).
    k = 2 * (width * height + width + height).bit_length() + 2
    scale, diag = 1 << k, math.isqrt(2 << (2 * k))
    # The small loop's floats: any g or f is at most (cells + width + height) diagonal steps,
    # and with a query's base offset (_search_small) all values lie in ±(2^53 − 1).
    span = (width * height + width + height + 1) * diag
    small = small and 2 * span + 4 < _EXACT_FLOAT
    stride = wide_stride(width) if small else width
    rows = successor_rows(stride, connectivity, k, small)
    if not small:
        return _Tables(False, scale, diag, stride, rows, heading_offsets(stride), {}, [], 0, 0.0)
    octile, centre = octile_table(height, width, k, connectivity)
    back_steps = {h << 8: (dx + dy * stride, dx, dy, int(bool(dx and dy)))
                  for h, (dx, dy) in enumerate(HEADINGS)}
    return _Tables(True, scale, diag, stride, rows, [], back_steps, octile, centre, float(span))

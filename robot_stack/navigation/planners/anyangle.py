"""Any-angle paths: Theta* and line-of-sight smoothing of a grid path.

A straight leg between two cell centres is allowed when every cell the segment touches is
free, including both cells beside a point where it passes exactly through a cell corner (the
robot must not scrape a corner, as with "no corner cutting" in `astar`). Leg cost is the
Euclidean distance in cells.
"""

from __future__ import annotations

import itertools
import math
from heapq import heappop, heappush

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.astar import INF, astar
from robot_stack.navigation.planners.layout import PaddedGrid
from robot_stack.navigation.planners.result import PlanResult, check_endpoint


def line_of_sight(grid: GridMap, a: Cell, b: Cell) -> bool:
    """True if the straight segment between the centres of `a` and `b` touches only free cells."""
    return all(grid.is_free(c) for c in supercover(a, b))


def supercover(a: Cell, b: Cell) -> list[Cell]:
    """Every cell the segment between cell centres `a` and `b` passes through or touches.

    At an exact corner crossing both side cells are included (conservative).
    """
    (x0, y0), (x1, y1) = a, b
    dx, dy = abs(x1 - x0), abs(y1 - y0)
    sx, sy = (1 if x1 > x0 else -1), (1 if y1 > y0 else -1)
    x, y = x0, y0
    cells = [(x, y)]
    # Walk the grid lines the segment crosses (Amanatides–Woo), in integer arithmetic: the
    # segment crosses a vertical line at parameter (2i+1)/(2dx), a horizontal one at (2j+1)/(2dy).
    ix = iy = 0
    while ix < dx or iy < dy:
        lhs = (1 + 2 * ix) * dy   # compare (2ix+1)/dx with (2iy+1)/dy without division
        rhs = (1 + 2 * iy) * dx
        if iy >= dy or (ix < dx and lhs < rhs):
            x += sx
            ix += 1
        elif ix >= dx or rhs < lhs:
            y += sy
            iy += 1
        else:  # through a corner: touch both side cells, then step diagonally
            cells.append((x + sx, y))
            cells.append((x, y + sy))
            x, y = x + sx, y + sy
            ix, iy = ix + 1, iy + 1
        cells.append((x, y))
    return cells


def smooth_path(grid: GridMap, path: list[Cell]) -> list[Cell]:
    """Greedy line-of-sight shortcutting: keep a waypoint only where the view is blocked."""
    if len(path) <= 2:
        return list(path)
    out = [path[0]]
    anchor = 0
    for i in range(2, len(path)):
        if not line_of_sight(grid, path[anchor], path[i]):
            out.append(path[i - 1])
            anchor = i - 1
    out.append(path[-1])
    return out


def smoothed_astar(grid: GridMap, start: Cell, goal: Cell, connectivity: int = 8) -> PlanResult:
    """A* followed by `smooth_path`; cost is the Euclidean length of the smoothed waypoints."""
    res = astar(grid, start, goal, connectivity)
    if not res.found:
        return res
    pts = smooth_path(grid, res.path)
    return PlanResult(True, pts, _length(pts), res.expanded)


def theta_star(grid: GridMap, start: Cell, goal: Cell) -> PlanResult:
    """Theta* (Nash et al. 2007) over the 8-connected grid: waypoints with any-angle legs.

    Raises UserInputError if start or goal is outside the map or blocked.
    """
    check_endpoint(grid, start, "start")
    check_endpoint(grid, goal, "goal")
    pg = PaddedGrid(grid)
    free = pg.free
    moves = pg.moves(8)
    s, t = pg.index(start), pg.index(goal)
    gx, gy = goal
    g = {s: 0.0}
    parent = {s: s}
    closed: set[int] = set()
    heap: list[tuple[float, int]] = [(math.hypot(start[0] - gx, start[1] - gy), s)]
    expanded = 0
    while heap:
        _, i = heappop(heap)
        if i in closed:
            continue
        closed.add(i)
        expanded += 1
        if i == t:
            break
        pi = parent[i]
        pcell = pg.cell(pi)
        for m in moves:
            j = i + m.offset
            if j in closed or not free[j]:
                continue
            if m.side_a and not (free[i + m.side_a] and free[i + m.side_b]):
                continue
            jc = pg.cell(j)
            # Path 2 of Theta*: connect j straight to i's parent when it can see it.
            if pi != i and line_of_sight(grid, pcell, jc):
                cand, par = g[pi] + math.dist(pcell, jc), pi
            else:
                cand, par = g[i] + m.cost, i
            if cand < g.get(j, INF):
                g[j] = cand
                parent[j] = par
                heappush(heap, (cand + math.hypot(jc[0] - gx, jc[1] - gy), j))
    if t not in closed:
        return PlanResult(found=False, expanded=expanded)
    pts = [goal]
    i = t
    while parent[i] != i:
        i = parent[i]
        pts.append(pg.cell(i))
    pts.reverse()
    return PlanResult(True, pts, g[t], expanded)


def _length(pts: list[Cell]) -> float:
    return sum(math.dist(a, b) for a, b in itertools.pairwise(pts))

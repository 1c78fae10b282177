"""Shortest-path distance from every cell to one goal cell (a full backwards search).

The training environment uses this for its observation hints and its shaping potential, and
the evaluation uses it for SPL's shortest length, so it runs once per goal and must be fast:
4-connected is a breadth-first search (unit costs), 8-connected a Dijkstra with √2 diagonals
and no corner cutting (the same moves as `astar`). Both are tight loops over flat int indices.
"""

from __future__ import annotations

from collections import deque
from heapq import heappop, heappush

import numpy as np
from numpy.typing import NDArray

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.layout import PaddedGrid
from robot_stack.navigation.planners.result import check_connectivity, check_endpoint

INF = float("inf")


def geodesic_distance(grid: GridMap, goal: Cell, connectivity: int = 4,
                      extra_blocked: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """Distance in cells from each cell to `goal`; shape (height, width), indexed [y, x].

    Blocked and unreachable cells are `inf`; the goal is 0. The moves are symmetric, so this is
    also the distance from the goal. extra_blocked: optional (height, width) bool array of
    additional blocked cells. Raises UserInputError if the goal is outside the map or blocked.
    """
    check_connectivity(connectivity)
    check_endpoint(grid, goal, "goal")
    pg = PaddedGrid(grid, extra_blocked)
    t = pg.index(goal)
    if not pg.free[t]:
        return np.full((grid.height, grid.width), INF)
    dist = _bfs(pg, t) if connectivity == 4 else _dijkstra8(pg, t)
    return pg.unpad(np.asarray(dist, dtype=np.float64))


def _bfs(pg: PaddedGrid, source: int) -> list[float]:
    free = pg.free
    s = pg.stride
    offsets = (1, s, -1, -s)
    dist = [INF] * pg.size
    dist[source] = 0.0
    queue = deque([source])
    pop, push = queue.popleft, queue.append
    while queue:
        i = pop()
        d = dist[i] + 1.0
        for off in offsets:
            j = i + off
            if free[j] and dist[j] == INF:
                dist[j] = d
                push(j)
    return dist


def _dijkstra8(pg: PaddedGrid, source: int) -> list[float]:
    free = pg.free
    moves = [(m.offset, m.cost, m.side_a, m.side_b) for m in pg.moves(8)]
    dist = [INF] * pg.size
    done = bytearray(pg.size)
    dist[source] = 0.0
    heap: list[tuple[float, int]] = [(0.0, source)]
    while heap:
        d, i = heappop(heap)
        if done[i]:
            continue
        done[i] = 1
        for off, cost, side_a, side_b in moves:
            j = i + off
            if done[j] or not free[j]:
                continue
            if side_a and not (free[i + side_a] and free[i + side_b]):
                continue
            nd = d + cost
            if nd < dist[j]:
                dist[j] = nd
                heappush(heap, (nd, j))
    return dist

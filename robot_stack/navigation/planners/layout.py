"""A flat, padded view of a grid that the search loops index with plain ints.

The occupancy is padded with one ring of blocked cells, so a neighbour of any in-map cell is a
valid index and the inner loops need no bounds checks. Cell (x, y) has flat index
`(y + 1) * stride + (x + 1)` with `stride = width + 2`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robot_stack.navigation.grid import Cell, GridMap
from robot_stack.navigation.planners.result import SQRT2

# (dx, dy) per heading index, counter-clockwise from +x in 45° steps (as navigation.actions).
HEADINGS: tuple[Cell, ...] = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))


@dataclass(frozen=True)
class Move:
    """One neighbour step in flat-index terms.

    offset: flat index delta. cost: 1 or √2. side_a/side_b: offsets of the two orthogonal
    neighbours a diagonal step squeezes between (both must be free: no corner cutting); 0 for
    axis steps.
    """

    offset: int
    cost: float
    side_a: int
    side_b: int


class PaddedGrid:
    """Free-cell lookup over the padded, flattened map (see module docstring)."""

    def __init__(self, grid: GridMap, extra_blocked: NDArray[np.bool_] | None = None) -> None:
        if extra_blocked is not None and extra_blocked.shape != grid.occupied.shape:
            raise ValueError(f"extra_blocked has shape {extra_blocked.shape}, the map {grid.occupied.shape}")
        occ = grid.occupied if extra_blocked is None else (grid.occupied | extra_blocked)
        self.width = grid.width
        self.height = grid.height
        self.stride = grid.width + 2
        self.size = self.stride * (grid.height + 2)
        padded = np.zeros((grid.height + 2, self.stride), dtype=bool)
        np.logical_not(occ, out=padded[1:-1, 1:-1])
        self.free_array: NDArray[np.bool_] = padded.ravel()
        # A Python list of bools indexes ~3x faster than a numpy array inside a Python loop.
        self.free: list[bool] = self.free_array.tolist()

    def index(self, cell: Cell) -> int:
        return (cell[1] + 1) * self.stride + cell[0] + 1

    def cell(self, index: int) -> Cell:
        y, x = divmod(index, self.stride)
        return (x - 1, y - 1)

    def moves(self, connectivity: int) -> list[Move]:
        """Neighbour steps in a fixed order (axis steps first): the order is part of tie-breaking."""
        s = self.stride
        out = [Move(1, 1.0, 0, 0), Move(s, 1.0, 0, 0), Move(-1, 1.0, 0, 0), Move(-s, 1.0, 0, 0)]
        if connectivity == 8:
            out += [Move(dx + dy * s, SQRT2, dx, dy * s) for dx, dy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        return out

    def unpad(self, flat: NDArray[np.float64]) -> NDArray[np.float64]:
        """A padded flat per-cell array back to shape (height, width), indexed [y, x]."""
        return flat.reshape(self.height + 2, self.stride)[1:-1, 1:-1].copy()

    def octile_to(self, goal: Cell, connectivity: int) -> list[float]:
        """Per flat index, the octile (8-conn) or Manhattan (4-conn) distance to `goal`, in cells."""
        ys, xs = np.divmod(np.arange(self.size), self.stride)
        dx = np.abs(xs - 1 - goal[0]).astype(np.float64)
        dy = np.abs(ys - 1 - goal[1]).astype(np.float64)
        h = np.maximum(dx, dy) + (SQRT2 - 1.0) * np.minimum(dx, dy) if connectivity == 8 else dx + dy
        result: list[float] = h.tolist()
        return result

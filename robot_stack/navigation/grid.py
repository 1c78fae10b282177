"""The grid map every other navigation module works on.

Coordinates (DESIGN.md, REP-103): a cell is `(x, y)` with `x` the column from the left and `y`
the row from the **bottom**, as in ROS map_server. `occupied[y, x]` is True where the cell is
blocked, so row 0 of the array is the bottom row of the map (plot with `origin="lower"`).
World frame: metres; the centre of cell (x, y) is
`origin + ((x + 0.5) * cell_size_m, (y + 0.5) * cell_size_m)`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Cell = tuple[int, int]


@dataclass(frozen=True, eq=False)
class GridMap:
    """Boolean occupancy grid with metric placement; optional start and goal cells.

    `occupied` has shape (height, width) and is indexed `[y, x]` (y from the bottom).
    The array is made read-only on construction so a map can be shared safely.
    """

    occupied: NDArray[np.bool_]
    cell_size_m: float = 1.0
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    start: Cell | None = None
    goal: Cell | None = None
    name: str = ""
    meta: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        occ = np.array(self.occupied, dtype=bool, copy=True)
        if occ.ndim != 2 or occ.shape[0] == 0 or occ.shape[1] == 0:
            raise ValueError(f"occupancy must be a non-empty 2-D array, got shape {occ.shape}")
        if not (self.cell_size_m > 0 and np.isfinite(self.cell_size_m)):
            raise ValueError(f"cell_size_m must be a positive finite number, got {self.cell_size_m}")
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)

    @property
    def width(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def height(self) -> int:
        return int(self.occupied.shape[0])

    def in_bounds(self, cell: Cell) -> bool:
        x, y = cell
        return 0 <= x < self.width and 0 <= y < self.height

    def is_free(self, cell: Cell) -> bool:
        """True if the cell is inside the map and not blocked."""
        return self.in_bounds(cell) and not bool(self.occupied[cell[1], cell[0]])

    def cell_center(self, cell: Cell) -> tuple[float, float]:
        """World coordinates (m) of the centre of a cell."""
        ox, oy = self.origin_xy_m
        return (ox + (cell[0] + 0.5) * self.cell_size_m, oy + (cell[1] + 0.5) * self.cell_size_m)

    def world_to_cell(self, x_m: float, y_m: float) -> Cell:
        """The cell containing a world point (may be out of bounds; check `in_bounds`)."""
        ox, oy = self.origin_xy_m
        return (int(np.floor((x_m - ox) / self.cell_size_m)),
                int(np.floor((y_m - oy) / self.cell_size_m)))

    def occupied_cells(self) -> list[Cell]:
        """Blocked cells as (x, y), sorted by y then x."""
        ys, xs = np.nonzero(self.occupied)
        return [(int(x), int(y)) for y, x in zip(ys, xs, strict=True)]

    def with_endpoints(self, start: Cell | None, goal: Cell | None) -> GridMap:
        return GridMap(self.occupied, self.cell_size_m, self.origin_xy_m, start, goal,
                       self.name, dict(self.meta))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GridMap):
            return NotImplemented
        return (self.occupied.shape == other.occupied.shape
                and bool(np.array_equal(self.occupied, other.occupied))
                and self.cell_size_m == other.cell_size_m
                and self.origin_xy_m == other.origin_xy_m
                and self.start == other.start and self.goal == other.goal)

    __hash__ = None  # type: ignore[assignment]

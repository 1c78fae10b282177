"""What every grid planner returns, and the checks they share."""

from __future__ import annotations

from dataclasses import dataclass, field

from robot_stack.errors import UserInputError
from robot_stack.navigation.grid import Cell, GridMap

SQRT2 = 2.0 ** 0.5


@dataclass(frozen=True)
class PlanResult:
    """A planner's answer.

    found: whether the goal was reached. path: cells from start to goal inclusive (empty when
    not found); for any-angle planners these are waypoints, not adjacent cells. cost: path
    length in cell units (an axis step is 1, a diagonal √2, any-angle legs are Euclidean);
    `inf` when not found. expanded: nodes taken off the open list (a work measure).
    """

    found: bool
    path: list[Cell] = field(default_factory=list)
    cost: float = float("inf")
    expanded: int = 0


def check_connectivity(connectivity: int) -> None:
    if connectivity not in (4, 8):
        raise UserInputError(f"connectivity must be 4 or 8, got {connectivity}")


def check_endpoint(grid: GridMap, cell: Cell, what: str) -> None:
    """Raise UserInputError if `cell` is outside the map or blocked (`what` is 'start'/'goal')."""
    x, y = cell
    if not grid.in_bounds(cell):
        raise UserInputError(f"{what} ({x}, {y}) is outside the {grid.width}x{grid.height} map")
    if not grid.is_free(cell):
        raise UserInputError(f"{what} ({x}, {y}) is on an obstacle")

"""Moving obstacles: never into walls, the robot or each other; seeded; batch == single env."""

from __future__ import annotations

import numpy as np
import pytest

from robot_stack.navigation.moving import MovingObstacles, MovingObstaclesBatch
from robot_stack.navigation.presets import make_preset


@pytest.mark.parametrize("connectivity", [4, 8])
def test_movers_respect_walls_robots_goal_and_each_other(connectivity: int) -> None:
    grid = make_preset("paper-env1")
    rng = np.random.default_rng(0)
    n, k = 16, 12
    robots = np.zeros((n, 2), dtype=np.int64)
    goal = np.tile(np.array([[19, 19]]), (n, 1, 1))
    batch = MovingObstaclesBatch.spawn(grid.occupied, n, k, rng, avoid=robots[:, None, :], move_prob=0.8,
                                       connectivity=connectivity, keep_clear=goal)
    moved = 0
    for step in range(300):
        before = batch.positions.copy()
        # robots wander along the bottom row so they sometimes sit next to a mover
        robots[:, 0] = step % 20
        robots[:, 1] = (step // 20) % 2
        batch.step(robots, rng)
        after = batch.positions
        step_len = np.abs(after - before)
        assert step_len.max() <= 1
        if connectivity == 4:
            assert np.all(step_len.sum(axis=2) <= 1)
        moved += int(np.any(step_len > 0, axis=2).sum())
        assert not np.any(grid.occupied[after[..., 1], after[..., 0]])
        assert np.all((after >= 0) & (after < 20))
        mover_moved_onto_robot = np.any(np.all(after == robots[:, None, :], axis=2) &
                                        np.any(step_len > 0, axis=2), axis=1)
        assert not mover_moved_onto_robot.any()
        assert not np.any(np.all(after == goal, axis=2))
        flat = after[..., 1] * 20 + after[..., 0]
        assert all(len(set(row.tolist())) == k for row in flat), "two movers on one cell"
    assert moved > 0.5 * 300 * n * k * 0.8 * 0.5  # they do move


def test_diagonal_moves_never_cut_wall_corners() -> None:
    static = np.array([[False, True], [True, False]])  # (0,0) and (1,1) free, diagonal between walls
    batch = MovingObstaclesBatch(static, np.array([[[0, 0]]]), move_prob=1.0, connectivity=8)
    rng = np.random.default_rng(1)
    for _ in range(200):
        batch.step(np.array([[5, 5]]), rng)
        assert batch.positions[0, 0].tolist() == [0, 0]


def test_seeded_runs_repeat_and_batch_matches_single() -> None:
    grid = make_preset("paper-env2")

    def run(seed: int) -> list[tuple[int, int]]:
        rng = np.random.default_rng(seed)
        movers = MovingObstacles.spawn(grid.occupied, 6, rng, avoid=[(0, 0)], keep_clear=[(28, 28)])
        for _ in range(50):
            movers.step((0, 0), rng)
        return movers.cells()

    assert run(3) == run(3)
    assert run(3) != run(4)
    rng = np.random.default_rng(3)
    batch = MovingObstaclesBatch.spawn(grid.occupied, 1, 6, rng, avoid=np.array([[[0, 0]]]),
                                       keep_clear=np.array([[[28, 28]]]))
    for _ in range(50):
        batch.step(np.array([[0, 0]]), rng)
    assert [tuple(c) for c in batch.positions[0].tolist()] == run(3)


def test_occupancy_and_zero_move_probability() -> None:
    static = np.zeros((4, 5), dtype=bool)
    batch = MovingObstaclesBatch(static, np.array([[[1, 2], [4, 0]], [[0, 0], [3, 3]]]), move_prob=0.0)
    batch.step(np.array([[2, 2], [2, 2]]), np.random.default_rng(0))
    occ = batch.occupancy()
    assert occ.shape == (2, 4, 5)
    assert occ[0, 2, 1]
    assert occ[0, 0, 4]
    assert occ[1, 0, 0]
    assert occ[1, 3, 3]
    assert occ.sum() == 4
    with pytest.raises(ValueError, match="move_prob"):
        MovingObstaclesBatch(static, np.zeros((1, 1, 2), dtype=np.int64), move_prob=1.5)
    with pytest.raises(ValueError, match="do not fit"):
        MovingObstaclesBatch.spawn(np.ones((2, 2), dtype=bool), 1, 1, np.random.default_rng(0))

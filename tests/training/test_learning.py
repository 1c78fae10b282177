"""Behaviour: the agent really learns. Greedy success on held-out pairs after a short training run."""

from __future__ import annotations

import pytest

from robot_stack.navigation.observation import ObservationSpec
from training.evaluate import greedy_success
from training.presets import get_preset
from training.trainer import TrainConfig, train
from training.vec_env import EnvConfig


def _greedy_success(agent, env_cfg: EnvConfig, episodes: int = 200) -> float:  # type: ignore[no-untyped-def]
    return greedy_success(agent, env_cfg, episodes, seed=99, split="eval")


def test_dqn_learns_a_tiny_map_from_local_features_only() -> None:
    # No geodesic hints and no shaping: plain DQN must learn the map from a 3×3 window and the
    # goal vector, and succeed on start/goal pairs it never trained on.
    env = EnvConfig(map="random:6x6:4", mode="known", max_steps=40,
                    observation=ObservationSpec(features=("occupancy", "goal"), window=3))
    agent = get_preset("dqn", eps_decay=0.01, target_every=200, hidden=(64, 64), batch_size=64,
                       learning_starts=500)
    untrained = train(TrainConfig(algo="dqn", agent=agent, env=env, n_envs=8, steps=8, progress=False))
    trained = train(TrainConfig(algo="dqn", agent=agent, env=env, seed=0, n_envs=8, steps=80_000,
                                progress=False))
    before, after = _greedy_success(untrained.agent, env), _greedy_success(trained.agent, env)
    assert after >= 0.9, (before, after)
    assert after > before + 0.3


@pytest.mark.slow
def test_idqn_reaches_the_paper_env1_target() -> None:
    env = EnvConfig(map="paper-env1")
    res = train(TrainConfig(algo="idqn", agent=get_preset("idqn"), env=env, steps=300_000, progress=False))
    assert _greedy_success(res.agent, env, 1000) >= 0.99

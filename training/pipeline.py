"""Train → curve → export → evaluate, the sequence behind `robot-stack train` and `compare`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from robot_stack.artifact import load_manifest, write_manifest
from training.export import export_artifact
from training.plots import training_curve
from training.trainer import TrainConfig, TrainResult, config_to_json, train
from training.vec_env import VecGridEnv


def sample_observations(cfg: TrainConfig, n: int = 1000) -> np.ndarray:
    """Real held-out observations (several steps into random-walk episodes) for parity checks."""
    env = VecGridEnv(cfg.env, 100, seed=cfg.seed + 7, split="eval")
    rng = np.random.default_rng(cfg.seed + 7)
    obs = [env.reset()]
    while sum(len(o) for o in obs) < n:
        obs.append(env.step(rng.integers(0, env.actions.n, size=env.n)).obs)
    return np.concatenate(obs)[:n]


def train_and_export(cfg: TrainConfig, out: Path, eval_episodes: int = 200,
                     eval_seed: int = 12345) -> dict[str, Any]:
    """Train, write the curve and the artifact into `out`, evaluate it; returns a summary dict."""
    result: TrainResult = train(cfg, out)
    np.save(out / "episode_rewards.npy", result.episode_rewards)
    training_curve(result.episode_rewards, out / "training_curve.png",
                   f"{cfg.algo} on {cfg.env.map} (seed {cfg.seed})")
    meta = config_to_json(cfg)
    export_artifact(result.agent.q, sample_observations(cfg), out, observation=cfg.env.observation.to_json(),
                    action_set=VecGridEnv.action_table(cfg.env.action_set),
                    env=cfg.env.to_json(),
                    algorithm={"name": cfg.algo, "seed": cfg.seed, "hyperparameters": meta["agent"],
                               "n_envs": cfg.n_envs, "budget": meta["budget"],
                               "train_wall_s": round(result.wall_s, 2), "env_steps": result.env_steps,
                               "episodes": len(result.episode_rewards)})
    evaluation: dict[str, Any] = {}
    if eval_episodes > 0:
        from training.evaluate import evaluate_policy

        evaluation = evaluate_policy(out, cfg.env, eval_episodes, eval_seed)
        evaluation["seed"] = eval_seed
        manifest = load_manifest(out / "manifest.json")
        write_manifest(type(manifest)(**{**manifest.to_json(), "evaluation": evaluation}),
                       out / "manifest.json")
    return {"algo": cfg.algo, "seed": cfg.seed, "train_wall_s": result.wall_s, "env_steps": result.env_steps,
            "episodes": len(result.episode_rewards),
            "train_success_last": float(result.episode_success[-500:].mean()) if len(result.episode_success)
            else 0.0, "evaluation": evaluation, "out": str(out)}

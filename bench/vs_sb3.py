"""Our `dqn` preset against Stable-Baselines3's DQN on the same task, network and step budget.

Both learn paper-env1 (known map, grid4, Table 2 reward, the same observation features) with a
256-256 MLP, lr 1e-3, γ 0.99, batch 128, a 100k replay, 2k warm-up steps, gradient clipping 10.
Every `--eval-every` environment steps both are evaluated greedily by the same evaluator on the
same 200 held-out start/goal pairs (that time is not counted). Printed per agent: environment
steps per second of training, wall time (and steps) to the first evaluation at ≥ 95 % success,
and the ratios ours/SB3. Two SB3 set-ups are run: its defaults on one env (train_freq 4), and
64 envs in a DummyVecEnv with one gradient step per vector step (our update-to-data ratio).

    .venv/bin/python bench/vs_sb3.py [--steps 400000] [--budget-s 240] [--sb3 single,vec64] [--json]

Each agent stops at the target, the step budget or the wall-time budget, whichever comes first;
when SB3 misses the target its time ratio is printed as a lower bound (">= budget / ours").

Other processes loading the CPU slow all agents alike; the ratios are the figure to quote.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from training.evaluate import run_episodes
from training.presets import get_preset
from training.trainer import TrainConfig, train
from training.vec_env import EnvConfig

QFn = Callable[[np.ndarray], np.ndarray]


def held_out_success(q: QFn, env_cfg: EnvConfig, episodes: int = 200, seed: int = 777) -> float:
    ep, _ = run_episodes(env_cfg, lambda env, obs: np.argmax(q(obs), axis=1).astype(np.int64), episodes, seed)
    return float(ep.success.mean())


class Tracker:
    """Records (steps, training wall s, success) at each evaluation; stops at the target."""

    def __init__(self, env_cfg: EnvConfig, target: float) -> None:
        self.env_cfg, self.target = env_cfg, target
        self.points: list[tuple[int, float, float]] = []

    def __call__(self, q: QFn, steps: int, wall_s: float) -> bool:
        s = held_out_success(q, self.env_cfg)
        self.points.append((steps, wall_s, s))
        return s >= self.target

    def reached(self) -> tuple[int, float] | None:
        return next(((st, w) for st, w, s in self.points if s >= self.target), None)


def run_ours(env_cfg: EnvConfig, steps: int, eval_every: int, target: float, seed: int, budget_s: float
             ) -> dict[str, Any]:
    agent_cfg = get_preset("dqn")
    cfg = TrainConfig(algo="dqn", agent=agent_cfg, env=env_cfg, seed=seed, n_envs=64, steps=steps,
                      time_budget_s=budget_s,
                      log_every=max(1, eval_every // 64), progress=False)
    tracker = Tracker(env_cfg, target)
    res = train(cfg, on_log=lambda agent, st, w: tracker(agent.q_values, st, w))
    return _summary("ours dqn (64 envs, numpy)", res.env_steps, res.wall_s, tracker)


def run_sb3(env_cfg: EnvConfig, steps: int, eval_every: int, target: float, seed: int, n_envs: int,
            budget_s: float) -> dict[str, Any]:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    from training.env import GridNavEnv

    tracker = Tracker(env_cfg, target)

    class EvalCallback(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t0 = time.perf_counter()
            self.paused = 0.0
            self.next_eval = eval_every

        def _on_step(self) -> bool:
            if self.num_timesteps < self.next_eval:
                return True
            self.next_eval += eval_every
            wall = time.perf_counter() - self.t0 - self.paused
            t = time.perf_counter()
            q_net = self.model.q_net  # type: ignore[attr-defined]

            def q(obs: np.ndarray) -> np.ndarray:
                with torch.no_grad():
                    return q_net(torch.from_numpy(obs)).numpy()  # type: ignore[no-any-return]

            stop = tracker(q, self.num_timesteps, wall)
            self.paused += time.perf_counter() - t
            return not stop and wall < budget_s

    vec = make_vec_env(lambda: GridNavEnv(env_cfg), n_envs=n_envs, seed=seed)
    a = get_preset("dqn")
    # Same hyper-parameters; SB3 counts target_update_interval in environment steps.
    model = DQN("MlpPolicy", vec, learning_rate=a.lr, buffer_size=a.buffer_size,
                learning_starts=a.learning_starts,
                batch_size=a.batch_size, gamma=a.gamma, train_freq=4 if n_envs == 1 else 1, gradient_steps=1,
                target_update_interval=a.target_every * 64, exploration_fraction=0.1,
                exploration_final_eps=a.eps_end, max_grad_norm=a.grad_clip,
                policy_kwargs={"net_arch": list(a.hidden)}, seed=seed, device="cpu", verbose=0)
    cb = EvalCallback()
    model.learn(total_timesteps=steps, callback=cb)
    wall = time.perf_counter() - cb.t0 - cb.paused
    vec.close()
    name = "sb3 DQN (1 env, train_freq 4)" if n_envs == 1 else f"sb3 DQN ({n_envs} envs DummyVecEnv)"
    return _summary(name, int(model.num_timesteps), wall, tracker)


def env_only_throughput(env_cfg: EnvConfig, seconds: float = 3.0) -> dict[str, float]:
    """Environment stepping alone (random actions, 64 copies): ours vs a DummyVecEnv of GridNavEnv."""
    from stable_baselines3.common.env_util import make_vec_env

    from training.env import GridNavEnv
    from training.vec_env import VecGridEnv

    rng = np.random.default_rng(0)
    ours = VecGridEnv(env_cfg, 64, seed=0)
    ours.reset()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        ours.step(rng.integers(0, 4, size=64))
        n += 64
    ours_rate = n / (time.perf_counter() - t0)
    dummy = make_vec_env(lambda: GridNavEnv(env_cfg), n_envs=64, seed=0)
    dummy.reset()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        dummy.step(rng.integers(0, 4, size=64))
        n += 64
    dummy_rate = n / (time.perf_counter() - t0)
    dummy.close()
    return {"ours_vec_env_steps_per_s": round(ours_rate), "dummy_vec_env_steps_per_s": round(dummy_rate),
            "ratio": round(ours_rate / dummy_rate, 1)}


def _summary(name: str, steps: int, wall: float, tracker: Tracker) -> dict[str, Any]:
    hit = tracker.reached()
    return {"agent": name, "env_steps": steps, "wall_s": round(wall, 2),
            "steps_per_s": round(steps / wall, 1),
            "steps_to_target": hit[0] if hit else None, "wall_s_to_target": round(hit[1], 2) if hit else None,
            "final_success": tracker.points[-1][2] if tracker.points else None}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=400_000, help="environment step budget per agent")
    p.add_argument("--budget-s", type=float, default=240.0, help="training wall-time budget per agent")
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--target", type=float, default=0.95)
    p.add_argument("--sb3", default="single,vec64", help="SB3 set-ups: single, vec64")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    env_cfg = EnvConfig(map="paper-env1")
    stepping = env_only_throughput(env_cfg)
    results = [run_ours(env_cfg, args.steps, args.eval_every, args.target, args.seed, args.budget_s)]
    for setup in args.sb3.split(","):
        results.append(run_sb3(env_cfg, args.steps, args.eval_every, args.target, args.seed,
                               1 if setup == "single" else 64, args.budget_s))
    ours = results[0]
    for r in results[1:]:
        r["throughput_ratio_ours_over_sb3"] = round(ours["steps_per_s"] / r["steps_per_s"], 2)
        if ours["wall_s_to_target"] and r["wall_s_to_target"]:
            ratio = r["wall_s_to_target"] / ours["wall_s_to_target"]
            r["time_to_target_ratio_sb3_over_ours"] = round(ratio, 2)
        elif ours["wall_s_to_target"]:
            # SB3 missed the target within its budget: the ratio is at least budget / ours.
            r["time_to_target_ratio_sb3_over_ours"] = f">= {r['wall_s'] / ours['wall_s_to_target']:.1f}"
    if args.json:
        print(json.dumps({"env_stepping": stepping, "agents": results}))
        return
    print(f"env stepping only, 64 copies, random actions: "
          f"ours {stepping['ours_vec_env_steps_per_s']} steps/s, "
          f"DummyVecEnv {stepping['dummy_vec_env_steps_per_s']} steps/s, ratio {stepping['ratio']}")
    for r in results:
        print(f"{r['agent']:<36} {r['steps_per_s']:>9.0f} steps/s  to {args.target:.0%}: "
              f"{r['wall_s_to_target']} s ({r['steps_to_target']} steps)  final success {r['final_success']}")
        for k in ("throughput_ratio_ours_over_sb3", "time_to_target_ratio_sb3_over_ours"):
            if k in r:
                print(f"    {k}: {r[k]}")


if __name__ == "__main__":
    main()

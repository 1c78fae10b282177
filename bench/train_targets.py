"""Train IDQN and measure the issue's targets; prints one line per target and a JSON summary.

1. paper-env1, static, known map: success ≥ 99 % on 1,000 held-out start/goal pairs, SPL ≥ 0.97,
   trained within 300 s on this CPU.
2. Generalisation: unseen random 20×20 maps with 50 obstacles, success ≥ 95 %.
3. paper-env2 with 10 moving obstacles: IDQN's collision rate no worse than replanning A* on the
   same 1,000 held-out episodes.

Training stops at the time budget or earlier, when a greedy check on 200 *training-split*
episodes passes (so the held-out pairs/maps never influence training or stopping). The final
figures come from the exported ONNX file through onnxruntime (`training.evaluate`).

    .venv/bin/python bench/train_targets.py [--budget-s 300] [--only env1,maps,moving] [--out runs/targets]

`--only env1-local` runs the ablation without geodesic hints (what the network learns alone).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from robot_stack.navigation.observation import ObservationSpec
from training.baselines import PlannerPolicy
from training.evaluate import evaluate_policy, greedy_success, run_episodes, summarise
from training.export import export_artifact
from training.pipeline import sample_observations
from training.presets import get_preset
from training.trainer import TrainConfig, config_to_json, train
from training.vec_env import EnvConfig, VecGridEnv

MOVING = ObservationSpec(features=("occupancy", "moving", "goal", "heading", "geodesic"))
SCENARIOS = {
    "env1": EnvConfig(map="paper-env1", reward="eq7"),
    "maps": EnvConfig(map="random:20x20:50", mode="maps", reward="eq7"),
    "moving": EnvConfig(map="paper-env2", moving=10, action_set="grid5", observation=MOVING, reward="eq7"),
    # Ablation (not a target): no geodesic hints, so the network must learn the map itself.
    "env1-local": EnvConfig(map="paper-env1", reward="eq7",
                            observation=ObservationSpec(features=("occupancy", "goal", "heading"))),
}
STOP_AT = {"env1": 0.995, "maps": 0.98, "moving": 0.97, "env1-local": 0.99}


def _train_split_success(agent: Any, env_cfg: EnvConfig, episodes: int = 200) -> float:
    return greedy_success(agent, env_cfg, episodes, seed=4242, split="train")


def run(name: str, budget_s: float, out: Path, seed: int) -> dict[str, Any]:
    env_cfg = SCENARIOS[name]
    cfg = TrainConfig(algo="idqn", agent=get_preset("idqn"), env=env_cfg, seed=seed, time_budget_s=budget_s,
                      log_every=400, progress=False)
    t0 = time.perf_counter()
    res = train(cfg, on_log=lambda agent, st, w: _train_split_success(agent, env_cfg) >= STOP_AT[name])
    run_dir = out / name
    meta = config_to_json(cfg)
    export_artifact(res.agent.q, sample_observations(cfg), run_dir, observation=env_cfg.observation.to_json(),
                    action_set=VecGridEnv.action_table(env_cfg.action_set), env=env_cfg.to_json(),
                    algorithm={"name": "idqn", "seed": seed, "hyperparameters": meta["agent"]})
    ev = evaluate_policy(run_dir, env_cfg, 1000, seed=2024)
    row: dict[str, Any] = {"scenario": name, "train_wall_s": round(res.wall_s, 1), "env_steps": res.env_steps,
                           "wall_incl_checks_s": round(time.perf_counter() - t0, 1), **ev}
    if name == "moving":
        planner = PlannerPolicy("replan-astar", env_cfg.connectivity)
        ep, _ = run_episodes(env_cfg, planner, 1000, 2024, on_start=planner.on_start)
        base = summarise(ep)
        row["replan_astar"] = {k: base[k] for k in ("success_rate", "collision_rate", "spl")}
    return row


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--budget-s", type=float, default=300.0, help="training wall-time budget per scenario")
    p.add_argument("--only", default="env1,maps,moving")
    p.add_argument("--out", default="runs/targets")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    out = Path(args.out)
    rows = [run(n, args.budget_s, out, args.seed) for n in args.only.split(",")]
    for r in rows:
        line = (f"{r['scenario']:<7} trained {r['train_wall_s']:>6.1f} s ({r['env_steps']} steps): success "
                f"{r['success_rate']:.3f} [{r['success_ci95'][0]:.3f}, {r['success_ci95'][1]:.3f}], "
                f"SPL {r['spl']:.3f}, collisions {r['collision_rate']:.3f}")
        if "replan_astar" in r:
            line += f"; replanning A* collisions {r['replan_astar']['collision_rate']:.3f}"
        print(line)
    print(json.dumps(rows))


if __name__ == "__main__":
    main()

"""Train and evaluate every method on every scenario and seed, then write the report.

Scenarios are (map, movers) pairs. All methods of a scenario act in the same environment with
the same held-out episodes (same evaluation seed per training seed), the same action set
(grid4 on static maps; grid5 with `stay` when obstacles move, so replanning A* can wait) and
the same reward (only used for the Fig. 7 bars and for training).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from robot_stack.navigation.observation import ObservationSpec
from training.baselines import PLANNERS, PlannerPolicy
from training.evaluate import Episodes, evaluate_policy_episodes, run_episodes, summarise
from training.pipeline import train_and_export
from training.plots import path_overlay, radar, reward_bars
from training.presets import PRESETS, get_preset
from training.report import aggregate, iqm, stratified_bootstrap, write_report
from training.trainer import TrainConfig
from training.vec_env import EnvConfig

METHODS = (*PLANNERS, *PRESETS)


@dataclass(frozen=True)
class CompareConfig:
    envs: tuple[str, ...] = ("paper-env1", "paper-env2")
    moving: tuple[int, ...] = (0, 10)
    seeds: int = 3
    methods: tuple[str, ...] = METHODS
    time_budget_s: float | None = 60.0  # training wall time per (method, scenario, seed)
    steps: int | None = None  # ... or environment steps
    episodes: int | None = None  # ... or training episodes
    eval_episodes: int = 300
    reward: str = "eq7"
    n_envs: int = 64


def scenario_env(spec: str, moving: int, reward: str) -> EnvConfig:
    features = ("occupancy", "goal", "heading", "geodesic") + (("moving",) if moving else ())
    return EnvConfig(map=spec, mode="maps" if spec.startswith("random:") else "known", moving=moving,
                     action_set="grid5" if moving else "grid4",
                     observation=ObservationSpec(features=features),
                     reward=reward)


def _run_method(method: str, env_cfg: EnvConfig, seed: int, cfg: CompareConfig, run_dir: Path
                ) -> tuple[Episodes, dict[str, Any]]:
    eval_seed = 10_000 + seed
    if method in PLANNERS:
        policy = PlannerPolicy(method, env_cfg.connectivity)
        ep, _ = run_episodes(env_cfg, policy, cfg.eval_episodes, eval_seed, on_start=policy.on_start)
        ep.decision_us = [t * 1e6 for t in policy.decision_s]
        summary = summarise(ep)
        summary["train_wall_s"] = 0.0
        return ep, summary
    tc = TrainConfig(algo=method, agent=get_preset(method), env=env_cfg, seed=seed, n_envs=cfg.n_envs,
                     time_budget_s=cfg.time_budget_s, steps=cfg.steps, episodes=cfg.episodes, progress=False)
    run_dir.mkdir(parents=True, exist_ok=True)
    trained = train_and_export(tc, run_dir, eval_episodes=0)
    ep, summary = evaluate_policy_episodes(run_dir, env_cfg, cfg.eval_episodes, eval_seed)
    summary["train_wall_s"] = trained["train_wall_s"]
    return ep, summary


def run_compare(cfg: CompareConfig, out: Path, log: Any = sys.stderr) -> dict[str, Any]:
    """Run everything; writes out/report.md, out/report.json, figures and per-run artifacts."""
    scenarios: list[dict[str, Any]] = []
    pooled: dict[str, list[list[float]]] = {m: [] for m in cfg.methods}
    for spec in cfg.envs:
        for moving in cfg.moving:
            env_cfg = scenario_env(spec, moving, cfg.reward)
            tag = f"{spec.replace(':', '_')}-m{moving}"
            per_method: dict[str, list[dict[str, Any]]] = {m: [] for m in cfg.methods}
            rewards: dict[str, list[float]] = {m: [] for m in cfg.methods}
            overlay: dict[str, list[tuple[int, int]]] = {}
            grid0 = None
            overlay_ep: int | None = None
            for seed in range(cfg.seeds):
                for method in cfg.methods:
                    print(f"compare: {tag} seed {seed} {method}", file=log, flush=True)
                    run_dir = out / "runs" / tag / f"{method}-s{seed}"
                    ep, summary = _run_method(method, env_cfg, seed, cfg, run_dir)
                    per_method[method].append(summary)
                    rewards[method].extend(ep.rewards.tolist())
                    if seed == 0:
                        # Every method sees the same episodes for a seed: draw the longest one.
                        if overlay_ep is None:
                            overlay_ep = int(np.argmax(np.where(np.isfinite(ep.shortest_cells),
                                                                ep.shortest_cells, -1.0)))
                        overlay[method] = ep.paths[overlay_ep]
                        grid0 = ep.grids[overlay_ep]
            methods = {m: aggregate(v) for m, v in per_method.items()}
            for m in cfg.methods:
                pooled[m].append([r["success_rate"] for r in per_method[m]])
            figures = {}
            fig_dir = out / "figures"
            fig_dir.mkdir(parents=True, exist_ok=True)
            bars = fig_dir / f"rewards-{tag}.png"
            reward_bars({m: float(np.mean(v)) for m, v in rewards.items()},
                        {m: float(np.std(v)) for m, v in rewards.items()}, bars,
                        f"episode reward ({cfg.reward}), {spec}, {moving} movers")
            rad = fig_dir / f"radar-{tag}.png"
            radar(_radar(methods), rad, f"normalised objectives, {spec}, {moving} movers")
            figures["reward bars (Fig. 7)"] = str(bars.relative_to(out))
            figures["radar (Fig. 12)"] = str(rad.relative_to(out))
            if grid0 is not None:
                ov = fig_dir / f"paths-{tag}.png"
                path_overlay(grid0.occupied, overlay, ov,
                             f"paths, {spec}, {moving} movers (held-out episode {overlay_ep})")
                figures["path overlay (Figs. 8-9)"] = str(ov.relative_to(out))
            scenarios.append({"env": spec, "moving": moving, "action_set": env_cfg.action_set,
                              "methods": methods, "per_seed": per_method, "figures": figures,
                              "reward_mean": {m: float(np.mean(v)) for m, v in rewards.items()},
                              "reward_std": {m: float(np.std(v)) for m, v in rewards.items()}})
    overall = {m: {"iqm": iqm(np.concatenate(v)), "ci95": list(stratified_bootstrap(v, iqm))}
               for m, v in pooled.items() if v}
    budget = {"time_budget_s": cfg.time_budget_s, "steps": cfg.steps, "episodes": cfg.episodes}
    config = {"envs": list(cfg.envs), "moving": list(cfg.moving), "seeds": cfg.seeds,
              "methods": list(cfg.methods),
              "budget": budget, "eval_episodes": cfg.eval_episodes, "reward": cfg.reward, "overall": overall}
    write_report(out, scenarios, config)
    return {"report_md": str(out / "report.md"), "report_json": str(out / "report.json"), "overall": overall}


def _radar(methods: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    from training.report import radar_scores

    return radar_scores(methods)

"""Train and evaluate every method on every scenario and seed, then write the report.

Scenarios are (map, movers) pairs. All methods of a scenario act in the same environment with
the same held-out episodes (same evaluation seed per training seed), the same action set
(grid4 on static maps; grid5 with `stay` when obstacles move, so replanning A* can wait) and
the same reward (only used for the Fig. 7 bars and for training).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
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
            seed0: dict[str, Episodes] = {}
            for seed in range(cfg.seeds):
                for method in cfg.methods:
                    print(f"compare: {tag} seed {seed} {method}", file=log, flush=True)
                    run_dir = out / "runs" / tag / f"{method}-s{seed}"
                    ep, summary = _run_method(method, env_cfg, seed, cfg, run_dir)
                    per_method[method].append(summary)
                    rewards[method].extend(ep.rewards.tolist())
                    if seed == 0:
                        seed0[method] = ep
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
            if seed0:
                ov = fig_dir / f"paths-{tag}.png"
                write_overlay(seed0, ov, f"paths, {spec}, {moving} movers")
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


def check_same_episodes(episodes: Mapping[str, Episodes]) -> None:
    """Raise RuntimeError unless every method ran the same episodes (map, start, goal, movers)."""
    ref_name, ref = next(iter(episodes.items()))
    for name, ep in episodes.items():
        if len(ep.grids) != len(ref.grids):
            raise RuntimeError(f"compare: {name} ran {len(ep.grids)} episodes, {ref_name} {len(ref.grids)}")
        for i, (a, b) in enumerate(zip(ref.grids, ep.grids, strict=True)):
            same = a.start == b.start and a.goal == b.goal and np.array_equal(a.occupied, b.occupied)
            same = same and np.array_equal(ref.mover_trails[i][0], ep.mover_trails[i][0])
            if not same:
                raise RuntimeError(f"compare: held-out episode {i} differs between {ref_name} and {name}")


def overlay_episode(episodes: Mapping[str, Episodes]) -> int:
    """The episode to draw: solved by the most methods, then the longest (geodesic cells)."""
    ref = next(iter(episodes.values()))
    solved = np.sum([ep.success for ep in episodes.values()], axis=0)
    length = np.where(np.isfinite(ref.shortest_cells), ref.shortest_cells, -1.0)
    return int(np.lexsort((length, solved))[-1])


def outcome(ep: Episodes, i: int) -> str:
    return "reached" if ep.success[i] else "collided" if ep.collided[i] else "timed out"


def write_overlay(episodes: Mapping[str, Episodes], path: Path, title: str) -> int:
    """Every method's path in one common held-out episode, drawn to `path`; returns its index.

    Raises RuntimeError if the methods did not run identical episodes. The movers' trails drawn
    are those the first method met (movers never step onto the robot, so another method's
    trails can differ where it stood in a mover's way; their first cells are common).
    """
    check_same_episodes(episodes)
    i = overlay_episode(episodes)
    ref = next(iter(episodes.values()))
    grid = ref.grids[i]
    assert grid.start is not None  # run_episodes records both
    assert grid.goal is not None
    solved = sum(bool(ep.success[i]) for ep in episodes.values())
    path_overlay(grid.occupied, {m: ep.paths[i] for m, ep in episodes.items()}, path,
                 f"{title}\nheld-out episode {i}: {grid.start} \u2192 {grid.goal}, "
                 f"solved by {solved}/{len(episodes)} methods",
                 start=grid.start, goal=grid.goal,
                 outcomes={m: outcome(ep, i) for m, ep in episodes.items()},
                 mover_trails=ref.mover_trails[i] if ref.mover_trails else None)
    return i


def _radar(methods: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    from training.report import radar_scores

    return radar_scores(methods)

"""`robot-stack train`: train a DQN-family preset and export policy.onnx + manifest.json.

Writes into --out: metrics.jsonl (one record per log interval), episode_rewards.npy,
checkpoint.pt (tensors only), training_curve.png, policy.onnx and manifest.json (with the
evaluation figures of a quick held-out evaluation through onnxruntime).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from typing import Any

from robot_stack.errors import UserInputError
from training.cli import add_env_arguments, env_config_from_args, writable_dir


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", default="idqn", help="preset: dqn, ddqn, d3qn, edqn, idqn (default idqn)")
    add_env_arguments(parser)
    parser.add_argument("--seed", type=int, default=0, help="training seed (numpy and torch)")
    parser.add_argument("--out", required=True, help="output directory")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--episodes", type=int, help="stop after this many episodes")
    budget.add_argument("--steps", type=int, help="stop after this many environment steps")
    budget.add_argument("--time-budget-s", type=float, help="stop after this much wall time (default 120)")
    parser.add_argument("--n-envs", type=int, default=64, help="environments stepped together")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                        help="override an agent field (ablations), e.g. --set shaping=False --set n_step=1")
    parser.add_argument("--eval-episodes", type=int, default=200,
                        help="held-out episodes evaluated after export (0 = skip)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def parse_overrides(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise UserInputError(f"--set {item!r}: expected FIELD=VALUE")
        try:
            out[key.strip()] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key.strip()] = value
    return out


def run(args: argparse.Namespace) -> int:
    from training.presets import get_preset

    agent_cfg = get_preset(args.algo, **parse_overrides(args.set))
    env_cfg = env_config_from_args(args)
    for name in ("episodes", "steps", "time_budget_s", "n_envs"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            raise UserInputError(f"--{name.replace('_', '-')}: must be positive, got {value}")
    out = writable_dir(args.out)
    if args.episodes is None and args.steps is None and args.time_budget_s is None:
        args.time_budget_s = 120.0

    from training.pipeline import train_and_export
    from training.trainer import TrainConfig

    cfg = TrainConfig(algo=args.algo, agent=agent_cfg, env=env_cfg, seed=args.seed, n_envs=args.n_envs,
                      episodes=args.episodes, steps=args.steps, time_budget_s=args.time_budget_s,
                      progress=not args.no_progress)
    summary = train_and_export(cfg, out, eval_episodes=args.eval_episodes)
    if args.json:
        print(json.dumps(summary))
    else:
        ev = summary.get("evaluation") or {}
        print(f"trained {args.algo} on {env_cfg.map} in {summary['train_wall_s']:.1f} s "
              f"({summary['env_steps']} steps, {summary['episodes']} episodes); "
              f"held-out success {ev.get('success_rate', float('nan')):.3f}, "
              f"SPL {ev.get('spl', float('nan')):.3f}"
              f" -> {out / 'policy.onnx'}", file=sys.stderr)
    return 0

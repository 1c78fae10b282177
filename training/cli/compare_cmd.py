"""`robot-stack compare`: A*, replanning A*, the lattice optimum and DQN … IDQN on the paper's
maps, static and moving, over several seeds; writes report.md, report.json and figures."""

from __future__ import annotations

import argparse
import json

from robot_stack.errors import UserInputError
from training.cli import writable_dir


def _csv(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="paper-env1,paper-env2",
                        help="maps, comma separated (paper-env1, paper-env2, random:WxH:N, files)")
    parser.add_argument("--moving", default="0,10", help="mover counts, comma separated (default 0,10)")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per method (default 3)")
    parser.add_argument("--methods", default=None,
                        help="comma separated subset of astar, replan-astar, lattice, dqn, ddqn, d3qn, "
                             "edqn, idqn")
    parser.add_argument("--out", required=True, help="output directory")
    budget = parser.add_mutually_exclusive_group()
    budget.add_argument("--time-budget-s", type=float, help="training wall time per run (default 60)")
    budget.add_argument("--steps", type=int, help="training environment steps per run")
    budget.add_argument("--episodes", type=int, help="training episodes per run")
    parser.add_argument("--eval-episodes", type=int, default=300, help="held-out episodes per (method, seed)")
    parser.add_argument("--reward", choices=("eq13", "table2", "eq7"), default="eq7")
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def run(args: argparse.Namespace) -> int:
    from training.compare import METHODS, CompareConfig, run_compare
    from training.maps import resolve

    methods = _csv(args.methods) if args.methods else METHODS
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise UserInputError(f"--methods: unknown {unknown} (known: {', '.join(METHODS)})")
    try:
        moving = tuple(int(k) for k in _csv(args.moving))
    except ValueError:
        raise UserInputError(f"--moving: expected comma-separated integers, got {args.moving!r}") from None
    if any(k < 0 for k in moving) or not moving:
        raise UserInputError(f"--moving: counts must be >= 0, got {args.moving!r}")
    for name in ("seeds", "eval_episodes", "time_budget_s", "steps", "episodes"):
        v = getattr(args, name)
        if v is not None and v <= 0:
            raise UserInputError(f"--{name.replace('_', '-')}: must be positive, got {v}")
    envs = _csv(args.env)
    for spec in envs:
        resolve(spec)
    out = writable_dir(args.out)
    budget_s = args.time_budget_s if (args.time_budget_s or args.steps or args.episodes) else 60.0
    cfg = CompareConfig(envs=envs, moving=moving, seeds=args.seeds, methods=methods, time_budget_s=budget_s,
                        steps=args.steps, episodes=args.episodes, eval_episodes=args.eval_episodes,
                        reward=args.reward)
    summary = run_compare(cfg, out)
    print(json.dumps(summary) if args.json else f"wrote {summary['report_md']}")
    return 0

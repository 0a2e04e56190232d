"""The `uaicrl` command line: `uaicrl train ...`, `uaicrl expert ...` and `uaicrl bench env ...`."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from uaicrl_jax import experts
from uaicrl_jax.config import METHODS, ConfigError, TrainConfig, method_config, override
from uaicrl_jax.runner.train import TrainingError, load_run_config, make_env, train

USER_ERRORS = (ConfigError, TrainingError, experts.ExpertDataError, ValueError)


def _env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="gridworld", help="environment name (default: gridworld)")
    parser.add_argument("--setting", type=int, default=1, help="paper Gridworld map 1, 2 or 3 (default: 1)")
    parser.add_argument("--random-rate", type=float, default=0.01, help="p_s, chance of a random action (0.01)")
    parser.add_argument("--map", dest="map_file", help="a map file: rows of S (start), G (goal), X, '.'")


def _env_overrides(args: argparse.Namespace) -> list[str]:
    pairs = [f"env.name={args.env}", f"env.setting={args.setting}", f"env.random_rate={args.random_rate}"]
    if args.map_file:
        pairs.append(f"env.map_file={args.map_file}")
    return pairs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uaicrl", description="Inverse constrained RL with uncertainty (UAICRL) in JAX"
    )
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("train", help="train a method; all seeds in one compiled program")
    _env_arguments(run)
    run.add_argument("--method", default="icrl", help=f"one of {', '.join(METHODS)} (default: icrl)")
    run.add_argument("--seeds", type=int, default=5, help="number of seeds, vmapped (default: 5)")
    run.add_argument("--seed", type=int, default=0, help="first seed; seeds are seed..seed+n-1 (default: 0)")
    run.add_argument("--iterations", type=int, help="ICRL iterations (default: the config's)")
    run.add_argument("--risk", help="risk measure of the distributional solver: expectation, cvar or var")
    run.add_argument("--risk-level", type=float, help="alpha in (0, 1] for cvar/var")
    run.add_argument("--expert", help="expert .npz from `uaicrl expert` (default: make and cache one)")
    run.add_argument("--out", help="run directory (default: runs/<env>-<method>-<time>)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    run.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override any config field, e.g. --set solver.temperature=0.05 (repeatable)",
    )

    expert = commands.add_parser("expert", help="solve with the true constraint and store demonstrations")
    _env_arguments(expert)
    expert.add_argument("--episodes", type=int, default=20, help="number of demonstrations (default: 20)")
    expert.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    expert.add_argument("--out", required=True, help="output .npz file")
    expert.add_argument("--overwrite", action="store_true", help="replace an existing file")

    bench = commands.add_parser("bench", help="measure throughput").add_subparsers(dest="target", required=True)
    bench_env = bench.add_parser("env", help="random-action rollout throughput of a MuJoCo task")
    bench_env.add_argument("--env", required=True, help="a MuJoCo task, e.g. blocked-halfcheetah")
    bench_env.add_argument("--num-envs", type=int, default=1024, help="parallel environments per seed (1024)")
    bench_env.add_argument("--seeds", type=int, default=1, help="seeds, an outer vmap axis (default: 1)")
    bench_env.add_argument("--steps", type=int, default=1000, help="steps per timed run (default: 1000)")
    bench_env.add_argument("--repeats", type=int, default=3, help="timed runs; the best is reported (3)")
    bench_env.add_argument("--physics", choices=("faithful", "fast"), help="physics mode (default: the task's)")
    bench_env.add_argument("--noise", type=float, default=0.1, help="transition noise sigma (default: 0.1)")
    bench_env.add_argument("--noise-mode", default="gaussian", help="gaussian (the paper) or reference")
    bench_env.add_argument("--compare-brax", action="store_true", help="also time Brax's own MJX halfcheetah")
    bench_env.add_argument("--json", help="write the result here (default: print it)")
    return parser


def run_bench(args: argparse.Namespace) -> None:
    from uaicrl_jax.runner import bench

    result = bench.bench_env(
        args.env, args.num_envs, args.seeds, args.steps, args.repeats, args.physics, args.noise,
        args.noise_mode, args.compare_brax,
    )  # fmt: skip
    bench.print_env_result(result, args.json)


def train_config(args: argparse.Namespace) -> TrainConfig:
    if args.resume:
        if not args.out:
            raise ConfigError("--resume needs --out, the run directory to continue")
        config = dataclasses.replace(load_run_config(Path(args.out)), resume=True, overwrite=False)
        return override(config, [f"loop.iterations={args.iterations}"] if args.iterations else [])
    if args.seeds < 1:
        raise ConfigError(f"--seeds {args.seeds} must be at least 1")
    pairs = _env_overrides(args) + [f"seeds={','.join(str(args.seed + i) for i in range(args.seeds))}"]
    if args.iterations is not None:
        pairs.append(f"loop.iterations={args.iterations}")
    if args.risk is not None:
        pairs.append(f"solver.risk_measure={args.risk}")
    if args.risk_level is not None:
        pairs.append(f"solver.risk_level={args.risk_level}")
    if args.expert:
        pairs.append(f"expert.path={args.expert}")
    if args.out:
        pairs.append(f"out={args.out}")
    pairs += [f"overwrite={args.overwrite}", *args.set]
    if args.method not in METHODS:
        raise ConfigError(f"method {args.method!r} is not one of {', '.join(METHODS)}")
    return method_config(args.method, pairs)


def run_expert(args: argparse.Namespace) -> None:
    out = Path(args.out)
    if out.exists() and not args.overwrite:
        raise ConfigError(f"{str(out)!r} already exists; pass --overwrite to replace it")
    if args.episodes < 1:
        raise ConfigError(f"--episodes {args.episodes} must be at least 1")
    config = override(TrainConfig(), _env_overrides(args))
    env = make_env(config)
    arrays, meta = experts.generate(env, args.episodes, args.seed, config.solver)
    experts.save(out, arrays, meta)
    print(
        f"wrote {args.episodes} demonstrations to {out}: mean return {meta['returns_mean']:.3f}, "
        f"violation rate {meta['violation_rate']:.3f}"
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            config = train_config(args)
            train(config)
        elif args.command == "expert":
            run_expert(args)
        else:
            run_bench(args)
    except USER_ERRORS as error:
        print(f"uaicrl: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

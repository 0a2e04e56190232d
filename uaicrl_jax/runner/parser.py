"""The `uaicrl` command line's arguments: `build_parser()`, which needs no JAX (`runner.cli`)."""

from __future__ import annotations

import argparse

import envs
from uaicrl_jax import methods

METHODS = tuple(methods.METHODS)  # the method names, as `config.METHODS`
FORWARD_METHODS = tuple(name for name in METHODS if not methods.METHODS[name].learns_cost)
ICRL_METHODS = tuple(name for name in METHODS if methods.METHODS[name].learns_cost)


def _env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="gridworld", help="environment name (default: gridworld)")
    parser.add_argument("--setting", type=int, default=1, help="paper Gridworld map 1, 2 or 3 (default: 1)")
    parser.add_argument("--random-rate", type=float, default=0.01, help="p_s, chance of a random action (0.01)")
    parser.add_argument("--map", dest="map_file", help="a map file: rows of S (start), G (goal), X, '.'")
    parser.add_argument("--noise", type=float, default=0.1, help="MuJoCo tasks: transition noise sigma (0.1)")
    parser.add_argument("--noise-mode", default="gaussian", help="MuJoCo tasks: gaussian (the paper) or reference")
    parser.add_argument("--physics", help="MuJoCo tasks: faithful, fast or I/L solver caps, e.g. 16/16 (the task's)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uaicrl", description="Inverse constrained RL with uncertainty (UAICRL) in JAX"
    )
    parser.add_argument(
        "--import", dest="imports", action="append", default=[], metavar="FILE_OR_MODULE",
        help="a .py file or a module to run first: its envs.register / constraints.register calls add your own "
        "tasks and models (docs/extending.md); may be repeated",
    )  # fmt: skip
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("train", help="train a method; all seeds in one compiled program")
    _env_arguments(run)
    run.add_argument(
        "--method",
        help=f"one of {', '.join(METHODS)} (default: icrl on the Gridworld, ppo-lag on a continuous task)",
    )
    run.add_argument("--seeds", type=int, default=5, help="number of seeds, vmapped (default: 5)")
    run.add_argument("--wandb", metavar="PROJECT", help="also log to this Weights & Biases project (the wandb extra)")
    run.add_argument("--seed", type=int, default=0, help="first seed; seeds are seed..seed+n-1 (default: 0)")
    run.add_argument(
        "--iterations", type=int, help="loop iterations; of ppo, ppo-lag, dlpo on MuJoCo: PPO updates (default: preset)"
    )
    run.add_argument("--risk", help="risk measure of the distributional solver: expectation, cvar or var")
    run.add_argument("--risk-level", type=float, help="alpha in (0, 1] for cvar/var")
    run.add_argument("--expert", help="expert .npz from `uaicrl expert` (default: make and cache one)")
    run.add_argument("--out", help="run directory (default: runs/<env>-<method>-<time>)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    run.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    run.add_argument("--config", help="re-run a run's resolved config: its config.json (with --out, --set)")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override any config field, e.g. --set solver.temperature=0.05 (repeatable)",
    )

    expert = commands.add_parser("expert", help="solve with the true constraint and store demonstrations")
    _env_arguments(expert)
    expert.add_argument("--episodes", type=int, help="demonstrations (default: 20 Gridworld, Table B.1 MuJoCo)")
    expert.add_argument("--policy", help="MuJoCo: a `uaicrl train` run directory to take the policy from")
    expert.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    expert.add_argument(
        "--feasible-only", action="store_true", help="MuJoCo: keep only episodes that never pay the true cost"
    )
    expert.add_argument("--out", required=True, help="output .npz file")
    expert.add_argument("--overwrite", action="store_true", help="replace an existing file")

    sweep = commands.add_parser("sweep", help="run a grid of runs from a TOML spec, resumable (runner.sweep)")
    sweep.add_argument("spec", help="the sweep's TOML file: combine, [fixed] and [axes] of config fields")
    sweep.add_argument("--out", required=True, help="the sweep's folder: cells/, locks/, results.csv")
    sweep.add_argument("--dry-run", action="store_true", help="list the programs, cells and their state; run nothing")
    sweep.add_argument("--launcher", default="local", help="where the groups run: local (default), ray, slurm")
    sweep.add_argument("--address", help="--launcher ray: the Ray cluster's address (default: a local one)")

    report = commands.add_parser("report", help="tables and figures of a sweep's results.csv (runner.report)")
    report.add_argument("sweep_dir", metavar="DIR", help="a `uaicrl sweep` folder")
    report.add_argument(
        "--metrics", nargs="+", default=["feasible_reward", "violation_rate"], help="results.csv columns"
    )
    report.add_argument("--rows", nargs="+", default=["method"], help="fields whose values make the rows (method)")
    report.add_argument("--columns", nargs="*", default=[], help="fields whose value combinations make the columns")
    report.add_argument("--reference", help="published numbers in brackets: table2 or table_d1")
    report.add_argument("--std-scale", type=float, default=1.0, help="spread shown: this times the std (0.5: std/2)")
    report.add_argument(
        "--aggregate", default="mean", help="over seeds: mean (± std, the default) or iqm (interquartile mean, 95%% CI)"
    )
    report.add_argument("--out", help="also write the tables to this markdown file")
    report.add_argument("--overwrite", action="store_true", help="replace existing --out, --plot, --curves files")
    report.add_argument("--against", help="a numeric field: draw each metric against it into --plot")
    report.add_argument("--plot", help="the PNG of --against")
    report.add_argument("--curves", help="draw the training curves into this PNG")

    demos = commands.add_parser("import-demos", help="an expert file from your own demonstrations (docs/data.md)")
    demos.add_argument(
        "demonstrations",
        help="a .npz of per-step observations, actions and lengths or dones; with --minari a dataset id",
    )
    demos.add_argument("--minari", action="store_true", help="read a local Minari dataset (the minari extra)")
    _env_arguments(demos)
    demos.add_argument("--out", required=True, help="output expert .npz file")
    demos.add_argument("--overwrite", action="store_true", help="replace an existing file")
    export = commands.add_parser(
        "export-constraint", help="write a run's learned constraint to a file (uaicrl_jax.load_constraint reads it)"
    )
    export.add_argument("run", help="a `uaicrl train` run directory (or a sweep cell) of a method that learns a cost")
    export.add_argument("--out", required=True, help="output .npz file")
    export.add_argument("--seed", type=int, help="one of the run's seeds (default: its best, as `uaicrl expert`)")
    export.add_argument("--overwrite", action="store_true", help="replace an existing file")
    bench = commands.add_parser("bench", help="measure throughput").add_subparsers(dest="target", required=True)
    bench_env = bench.add_parser("env", help="random-action rollout throughput of a MuJoCo task")
    bench_env.add_argument("--env", required=True, help="a continuous task, e.g. blocked-halfcheetah or highway")
    bench_env.add_argument("--num-envs", type=int, default=1024, help="parallel environments per seed (1024)")
    bench_env.add_argument("--seeds", type=int, default=1, help="seeds, an outer vmap axis (default: 1)")
    bench_env.add_argument("--steps", type=int, default=1000, help="steps per timed run (default: 1000)")
    bench_env.add_argument("--repeats", type=int, default=3, help="timed runs; the best is reported (3)")
    bench_env.add_argument("--physics", help="faithful, fast or I/L (solver caps, e.g. 16/16; default: the task's)")
    bench_env.add_argument("--noise", type=float, default=0.1, help="transition noise sigma (default: 0.1)")
    bench_env.add_argument("--noise-mode", default="gaussian", help="gaussian (the paper) or reference")
    bench_env.add_argument("--compare-brax", action="store_true", help="also time Brax's own MJX halfcheetah")
    bench_env.add_argument(
        "--solver-loop",
        default="while",
        choices=envs.SOLVER_LOOPS,
        help="how MJX's solver iterates: while (MJX's), scan (same numbers), unrolled",
    )
    bench_env.add_argument(
        "--line-search",
        default="scan",
        choices=envs.LINE_SEARCHES,
        help="how its line search iterates: scan (MJX's) or while (same numbers)",
    )
    bench_env.add_argument(
        "--impl",
        default="jax",
        choices=envs.IMPLS,
        help="MJX's implementation: jax (its own code) or warp (MuJoCo Warp's kernels; needs warp-lang)",
    )
    bench_env.add_argument("--json", help="write the result here (default: print it)")
    bench_env.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    bench_train = bench.add_parser("train", help="PPO-Lag / DLPO training throughput, Brax PPO beside it")
    bench_train.add_argument("--env", required=True, help="a MuJoCo task, e.g. blocked-halfcheetah")
    bench_train.add_argument(
        "--method", default="dlpo", choices=FORWARD_METHODS, help="a method that learns no cost (default: dlpo)"
    )
    bench_train.add_argument("--num-envs", type=int, default=512, help="parallel environments per seed (512)")
    bench_train.add_argument("--seeds", type=int, default=1, help="seeds, vmapped (default: 1)")
    bench_train.add_argument("--updates", type=int, default=20, help="PPO updates per timed run (default: 20)")
    bench_train.add_argument("--repeats", type=int, default=2, help="timed runs; the best is reported (2)")
    bench_train.add_argument("--noise", type=float, default=0.1, help="transition noise sigma (default: 0.1)")
    bench_train.add_argument("--physics", help="faithful, fast or I/L (solver caps, e.g. 16/16; default: the task's)")
    bench_train.add_argument("--compare-brax", action="store_true", help="also time Brax's PPO on the same env")
    bench_train.add_argument("--impl", default="jax", choices=envs.IMPLS, help="MJX's implementation (jax)")
    bench_train.add_argument("--json", help="write the result here (default: print it)")
    bench_train.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    bench_icrl = bench.add_parser("icrl", help="time of each phase of an ICRL iteration")
    bench_icrl.add_argument("--env", required=True, help="a task, e.g. blocked-halfcheetah or gridworld")
    bench_icrl.add_argument("--method", default="uaicrl", help="an ICRL-family method (default: uaicrl)")
    bench_icrl.add_argument("--expert", help="expert .npz from `uaicrl expert` (the Gridworld: made and cached)")
    bench_icrl.add_argument("--noise", type=float, default=0.1, help="transition noise sigma (default: 0.1)")
    bench_icrl.add_argument("--seeds", type=int, default=4, help="seeds, vmapped (default: 4)")
    bench_icrl.add_argument("--repeats", type=int, default=2, help="timed runs per phase; the best is reported (2)")
    bench_icrl.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="override")
    bench_icrl.add_argument("--json", help="write the result here (default: print it)")
    bench_icrl.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    return parser

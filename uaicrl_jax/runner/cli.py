"""The `uaicrl` command line: `uaicrl train ...`, `uaicrl expert ...`, `uaicrl sweep SPEC ...`,
`uaicrl report DIR ...`, `uaicrl import-demos FILE --env TASK --out FILE`, `uaicrl export-constraint
RUN --out FILE` and `uaicrl bench env|train|icrl ...`.

Every run goes to one loop (`runner.train`) with one config (`config.TrainConfig`): on a tabular task
the Gridworld settings, on a continuous one the task's preset (`presets.preset`: the forward solver
alone for a method that learns no cost, the ICRL loop for one that does), then the flags and --set.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

import envs
from uaicrl_jax import experts, methods
from uaicrl_jax.config import METHODS, ConfigError, TrainConfig, assign, from_dict, method_defaults, override, validate
from uaicrl_jax.presets import icrl_preset, preset
from uaicrl_jax.runner.train import TrainingError, load_run_config, make_env, train

# Table B.1: 10 HalfCheetah, 50 the other MuJoCo tasks; the authors' HighD configs: 100
EXPERT_EPISODES = {"blocked-halfcheetah": 10, "highway": 100}

FORWARD_METHODS = tuple(name for name in METHODS if not methods.METHODS[name].learns_cost)
ICRL_METHODS = tuple(name for name in METHODS if methods.METHODS[name].learns_cost)
USER_ERRORS = (ConfigError, TrainingError, experts.ExpertDataError, ValueError)


def is_continuous(name: str) -> bool:
    """Whether task `name` is registered as continuous (an unknown name: one sentence listing the names)."""
    return envs.kind(name) == "continuous"


def _env_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="gridworld", help="environment name (default: gridworld)")
    parser.add_argument("--setting", type=int, default=1, help="paper Gridworld map 1, 2 or 3 (default: 1)")
    parser.add_argument("--random-rate", type=float, default=0.01, help="p_s, chance of a random action (0.01)")
    parser.add_argument("--map", dest="map_file", help="a map file: rows of S (start), G (goal), X, '.'")
    parser.add_argument("--noise", type=float, default=0.1, help="MuJoCo tasks: transition noise sigma (0.1)")
    parser.add_argument("--noise-mode", default="gaussian", help="MuJoCo tasks: gaussian (the paper) or reference")
    parser.add_argument("--physics", choices=("faithful", "fast"), help="MuJoCo tasks: physics (the task's default)")


def gridworld_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The env section that the Gridworld flags give."""
    return {"env.name": args.env, "env.setting": args.setting, "env.random_rate": args.random_rate,
            "env.map_file": args.map_file}  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uaicrl", description="Inverse constrained RL with uncertainty (UAICRL) in JAX"
    )
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("train", help="train a method; all seeds in one compiled program")
    _env_arguments(run)
    run.add_argument(
        "--method",
        help=f"one of {', '.join(METHODS)} (default: icrl on the Gridworld, ppo-lag on a continuous task)",
    )
    run.add_argument("--seeds", type=int, default=5, help="number of seeds, vmapped (default: 5)")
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
    report.add_argument("--against", help="a numeric field: draw each metric against it into --plot")
    report.add_argument("--plot", help="the PNG of --against")
    report.add_argument("--curves", help="draw the training curves into this PNG")

    demos = commands.add_parser("import-demos", help="an expert file from your own demonstrations (docs/data.md)")
    demos.add_argument("demonstrations", help="a .npz of per-step observations, actions and lengths or dones")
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
    bench_env.add_argument("--physics", choices=("faithful", "fast"), help="physics mode (default: the task's)")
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
    bench_train.add_argument("--physics", choices=("faithful", "fast"), help="physics mode (default: the task's)")
    bench_train.add_argument("--compare-brax", action="store_true", help="also time Brax's PPO on the same env")
    bench_train.add_argument("--impl", default="jax", choices=envs.IMPLS, help="MJX's implementation (jax)")
    bench_train.add_argument("--json", help="write the result here (default: print it)")
    bench_icrl = bench.add_parser("icrl", help="time of each phase of an ICRL iteration")
    bench_icrl.add_argument("--env", required=True, help="a task, e.g. blocked-halfcheetah or gridworld")
    bench_icrl.add_argument("--method", default="uaicrl", help="an ICRL-family method (default: uaicrl)")
    bench_icrl.add_argument("--expert", help="expert .npz from `uaicrl expert` (the Gridworld: made and cached)")
    bench_icrl.add_argument("--noise", type=float, default=0.1, help="transition noise sigma (default: 0.1)")
    bench_icrl.add_argument("--seeds", type=int, default=4, help="seeds, vmapped (default: 4)")
    bench_icrl.add_argument("--repeats", type=int, default=2, help="timed runs per phase; the best is reported (2)")
    bench_icrl.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="override")
    bench_icrl.add_argument("--json", help="write the result here (default: print it)")
    return parser


def run_bench(args: argparse.Namespace) -> None:
    from uaicrl_jax.runner import bench

    if args.target == "icrl":
        if not learns_cost(args.method):
            methods = ", ".join(ICRL_METHODS)
            raise ConfigError(f"bench icrl times an ICRL-family method ({methods}), not {args.method!r}")
        seeds = tuple(range(args.seeds))
        if is_continuous(args.env):
            start = icrl_preset(args.method, args.env, args.noise, seeds=seeds)
        else:  # the Gridworld's defaults; its demonstrations are made and cached as a run's
            start = assign(method_defaults(args.method), {"env.name": args.env, "seeds": seeds})
        config = override(assign(start, {"expert.path": args.expert}), args.set)
        bench.print_icrl_result(bench.bench_icrl(config, args.repeats), args.json)
        return
    if not is_continuous(args.env):
        continuous = [name for name in envs.names() if is_continuous(name)]
        raise ConfigError(
            f"bench {args.target} times a continuous task ({', '.join(continuous)}), not {args.env!r}; "
            "a Gridworld run's own timing is in its timing.json"
        )
    if args.target == "train":
        result = bench.bench_train(
            args.env, args.method, args.num_envs, args.seeds, args.updates, args.repeats, args.noise,
            args.physics, args.compare_brax, args.impl,
        )  # fmt: skip
        bench.print_train_result(result, args.json)
        return
    result = bench.bench_env(
        args.env, args.num_envs, args.seeds, args.steps, args.repeats, args.physics, args.noise,
        args.noise_mode, args.compare_brax, args.solver_loop, args.line_search, args.impl,
    )  # fmt: skip
    bench.print_env_result(result, args.json)


def run_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The fields that `uaicrl train`'s run flags give on every task (a flag left out: the config's own)."""
    if args.seeds < 1:
        raise ConfigError(f"--seeds {args.seeds} must be at least 1")
    given = {"loop.iterations": args.iterations, "solver.risk_measure": args.risk, "solver.risk_level": args.risk_level,
             "expert.path": args.expert, "out": args.out}  # fmt: skip
    fixed = {"seeds": tuple(range(args.seed, args.seed + args.seeds)), "overwrite": args.overwrite}
    return fixed | {key: value for key, value in given.items() if value is not None}


# `uaicrl train` options that a stored config.json fixes: refused with --resume and with --config
STORED_FLAGS = {"env": "--env", "setting": "--setting", "random_rate": "--random-rate", "map_file": "--map",
                "noise": "--noise", "noise_mode": "--noise-mode", "physics": "--physics", "method": "--method",
                "seeds": "--seeds", "seed": "--seed", "risk": "--risk", "risk_level": "--risk-level",
                "expert": "--expert", "overwrite": "--overwrite"}  # fmt: skip


def check_resume_flags(args: argparse.Namespace) -> None:
    """Refuse options that a resumed run cannot honour (it continues with its stored config)."""
    given = fixed_flags_given(args)
    if given:
        raise ConfigError(
            f"--resume continues the run as its config.json describes, so {', '.join(given)} cannot be "
            "given with it (only --iterations and --set loop.max_seconds=S may change); drop them or "
            "start a new run"
        )


def fixed_flags_given(args: argparse.Namespace, ignored: tuple[str, ...] = ()) -> list[str]:
    """The flags of STORED_FLAGS (a stored config's own values) given with other than their defaults."""
    defaults = build_parser().parse_args(["train"])
    return [
        flag for name, flag in STORED_FLAGS.items()
        if name not in ignored and getattr(args, name) != getattr(defaults, name)
    ]  # fmt: skip


def config_from_file(args: argparse.Namespace) -> TrainConfig:
    """The config a --config file holds (a run's config.json, or the config alone as JSON), as a new
    run: then --iterations, --set, --out and --overwrite."""
    given = fixed_flags_given(args, ignored=("overwrite",))
    if given or args.resume:
        raise ConfigError(
            f"--config runs the config the file describes, so {', '.join(given) or '--resume'} cannot be "
            "given with it; change fields with --set section.field=value"
        )
    path = Path(args.config)
    try:
        stored = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ConfigError(f"--config {str(path)!r} is not a readable JSON file ({error})") from None
    tree = stored.get("config", stored) if isinstance(stored, dict) else None
    if not isinstance(tree, dict):
        raise ConfigError(f"--config {str(path)!r} holds no config (a run's config.json has one under 'config')")
    config = dataclasses.replace(from_dict(TrainConfig, tree), out=args.out, overwrite=args.overwrite, resume=False)
    return validate(override(with_length(config, args.iterations), args.set))


def with_length(config: TrainConfig, iterations: int | None) -> TrainConfig:
    """`config` with --iterations, where given."""
    return config if iterations is None else assign(config, {"loop.iterations": iterations})


def train_config(args: argparse.Namespace) -> TrainConfig:
    if args.config:
        return config_from_file(args)
    if args.resume:
        if not args.out:
            raise ConfigError("--resume needs --out, the run directory to continue")
        check_resume_flags(args)
        config = dataclasses.replace(load_run_config(Path(args.out)), resume=True, overwrite=False)
        # --set may change only loop.max_seconds here: prepare_directory refuses any other change
        return override(with_length(config, args.iterations), args.set)
    continuous = is_continuous(args.env)
    method = args.method or ("ppo-lag" if continuous else "icrl")
    if method not in METHODS:
        raise ConfigError(f"method {method!r} is not one of {', '.join(METHODS)}")
    if continuous:
        return continuous_config(args, method)
    if args.physics or args.noise_mode != "gaussian":
        raise ConfigError(f"--physics and --noise-mode are for the MuJoCo tasks, not for env {args.env!r}")
    return override(assign(method_defaults(method), gridworld_flags(args) | run_flags(args)), args.set)


def learns_cost(method: str) -> bool:
    """Whether `method` (a name of the method table, or not) learns the constraint from demonstrations."""
    return method in methods.METHODS and methods.METHODS[method].learns_cost


def continuous_config(args: argparse.Namespace, method: str) -> TrainConfig:
    """A run on a continuous task: the task's preset (`presets.preset`), then the flags."""
    if args.map_file:
        raise ConfigError(f"--map is for Gridworld runs, not for env {args.env!r}")
    if args.expert and not learns_cost(method):
        raise ConfigError(f"--expert is for a method that learns the constraint; {method!r} reads no demonstrations")
    flags = run_flags(args) | ({"env.physics": args.physics} if args.physics else {})
    return override(assign(preset(method, args.env, args.noise, args.noise_mode), flags), args.set)


def continuous_expert(args: argparse.Namespace, episodes: int) -> tuple[dict, dict]:
    """Demonstrations from --policy RUN, or from a PPO-Lag preset run trained next to --out first."""
    from uaicrl_jax.runner.demonstrations import expert_from_run

    out = Path(args.out)
    run_dir = Path(args.policy) if args.policy else out.with_name(out.stem + "-ppo-lag")
    if not args.policy:
        config = preset("ppo-lag", args.env, args.noise, args.noise_mode, seeds=(args.seed,))
        config = assign(
            config, {"env.physics": args.physics, "out": str(run_dir), "resume": (run_dir / "config.json").is_file()}
        )
        print(f"training the PPO-Lag expert in {run_dir} (the preset's budget; pass --policy RUN to reuse a run)")
        train(config)
    return expert_from_run(run_dir, episodes, args.seed, args.feasible_only)


def run_expert(args: argparse.Namespace) -> None:
    out = free_output(args.out, args.overwrite)
    episodes = (
        args.episodes
        if args.episodes is not None
        else EXPERT_EPISODES.get(args.env, 50 if args.env in envs.MUJOCO_TASKS else 20)
    )
    if episodes < 1:
        raise ConfigError(f"--episodes {episodes} must be at least 1")
    if args.feasible_only and not is_continuous(args.env):
        raise ConfigError(f"--feasible-only is for the continuous tasks, not for env {args.env!r}")
    if is_continuous(args.env):
        arrays, meta = continuous_expert(args, episodes)
    else:
        config = assign(TrainConfig(), gridworld_flags(args))
        arrays, meta = experts.generate(make_env(config), episodes, args.seed)
    experts.save(out, arrays, meta)
    print(
        f"wrote {episodes} demonstrations to {out}: mean return {meta['returns_mean']:.3f}, "
        f"violation rate {meta['violation_rate']:.3f}"
    )


def free_output(path: str, overwrite: bool) -> Path:
    """--out as a file that may be written: not a folder, and not an existing file unless --overwrite."""
    out = Path(path)
    if out.is_dir() or out.is_symlink():
        raise ConfigError(f"--out {str(out)!r} is a {'folder' if out.is_dir() else 'symbolic link'}; give a file name")
    if out.exists() and not overwrite:
        raise ConfigError(f"{str(out)!r} already exists; pass --overwrite to replace it")
    return out


def run_import(args: argparse.Namespace) -> None:
    from uaicrl_jax.demo_import import from_plain_arrays

    out = free_output(args.out, args.overwrite)
    if not is_continuous(args.env):
        raise ConfigError(f"import-demos takes a continuous task, not {args.env!r} (`uaicrl expert` makes its data)")
    section = dataclasses.replace(
        TrainConfig().env, name=args.env, noise_std=args.noise, noise_mode=args.noise_mode, physics=args.physics
    )
    env = make_env(dataclasses.replace(TrainConfig(), env=section))
    source = Path(args.demonstrations)
    try:
        with np.load(source, allow_pickle=False) as stored:
            arrays = {name: stored[name] for name in stored.files}
    except (OSError, ValueError) as error:
        raise ConfigError(f"demonstrations {str(source)!r} are not a readable .npz of arrays ({error})") from None
    expert_arrays, meta, notes = from_plain_arrays(env, arrays, str(source))
    experts.save(out, expert_arrays, meta)
    for note in notes:
        print(f"note: {note}")
    print(f"wrote {meta['count']} demonstrations ({len(expert_arrays['actions'])} steps) of {args.env!r} to {out}")


def run_export(args: argparse.Namespace) -> None:
    from uaicrl_jax.runner.constraint_export import export

    out = free_output(args.out, args.overwrite)
    learned = export(Path(args.run), out, args.seed)
    meta = learned.meta
    print(f"wrote the {meta['method']} constraint of seed {meta['seed']} (iteration {meta['iteration']}) to {out}")


def run_report(args: argparse.Namespace) -> None:
    """Print (and with --out, write) the tables; draw the figures asked for."""
    from uaicrl_jax.runner import report

    if bool(args.against) != bool(args.plot):
        raise ConfigError("--against FIELD and --plot FILE.png go together")
    rows = report.read_results(Path(args.sweep_dir))
    text = report.report(rows, args.metrics, args.rows, args.columns, args.reference, args.std_scale, args.aggregate)
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    if args.against:
        print(
            f"wrote {report.plot_against(rows, args.metrics, args.rows, args.columns, args.against, Path(args.plot))}"
        )
    if args.curves:
        print(f"wrote {report.plot_curves(Path(args.sweep_dir), rows, args.rows, args.columns, Path(args.curves))}")


def main(argv: list[str] | None = None) -> int:
    envs.use_plain_cpu_scheduler()
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            train(train_config(args))
        elif args.command == "expert":
            run_expert(args)
        elif args.command == "sweep":
            from uaicrl_jax.runner import launchers

            return launchers.run_sweep(
                Path(args.spec), Path(args.out), args.dry_run, launcher=args.launcher, address=args.address
            )
        elif args.command == "report":
            run_report(args)
        elif args.command == "export-constraint":
            run_export(args)
        elif args.command == "import-demos":
            run_import(args)
        else:
            run_bench(args)
    except USER_ERRORS as error:
        print(f"uaicrl: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # the file system refused: read-only, full, missing folder
        where = f" {error.filename!r}" if error.filename else ""
        print(f"uaicrl: error: could not write or read{where}: {error.strerror or error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

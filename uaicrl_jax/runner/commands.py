"""What each `uaicrl` command does, on the arguments `runner.cli` parsed: `run(args)` dispatches."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

import envs
from uaicrl_jax import experts, methods
from uaicrl_jax.config import METHODS, ConfigError, TrainConfig, assign, from_dict, method_defaults, override, validate
from uaicrl_jax.presets import icrl_preset, preset
from uaicrl_jax.runner.imports import load_imports
from uaicrl_jax.runner.parser import ICRL_METHODS, build_parser
from uaicrl_jax.runner.train import TrainingError, default_out, load_run_config, make_env, recorded_config, train

# Table B.1: 10 HalfCheetah, 50 the other MuJoCo tasks; the authors' HighD configs: 100
EXPERT_EPISODES = {"blocked-halfcheetah": 10, "highway": 100}
USER_ERRORS = (ConfigError, TrainingError, experts.ExpertDataError, ValueError)


def is_continuous(name: str) -> bool:
    """Whether task `name` is registered as continuous (an unknown name: one sentence listing the names)."""
    return envs.kind(name) == "continuous"


def gridworld_flags(args: argparse.Namespace) -> dict[str, Any]:
    """The env section that the Gridworld flags give."""
    return {"env.name": args.env, "env.setting": args.setting, "env.random_rate": args.random_rate,
            "env.map_file": args.map_file}  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Carry out the parsed command; its exit status (a sweep's may be 75: partial)."""
    load_imports(args.imports)
    if args.command == "train":
        run_train(args)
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
    return 0


def run_train(args: argparse.Namespace) -> None:
    """`uaicrl train`; with --wandb its metrics also go to that W&B project."""
    config = train_config(args)
    if not args.wandb:
        train(config)
        return
    from uaicrl_jax.runner.wandb_log import WandbLog

    if not config.out:
        config = dataclasses.replace(config, out=str(default_out(config)))
    logger = WandbLog(args.wandb, config)
    logger.finish(train(config, on_chunk=logger))


def run_bench(args: argparse.Namespace) -> None:
    from uaicrl_jax.runner import bench

    if args.json:  # refused before minutes of measuring, not after
        free_output(args.json, args.overwrite)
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
    # a run's record as that run ran (`recorded_config`), a config alone as written
    config = recorded_config(tree) if "config" in stored else from_dict(TrainConfig, tree)
    config = dataclasses.replace(config, out=args.out, overwrite=args.overwrite, resume=False)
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
    from uaicrl_jax.demo_import import from_plain_arrays, minari_arrays

    out = free_output(args.out, args.overwrite)
    if not is_continuous(args.env):
        raise ConfigError(f"import-demos takes a continuous task, not {args.env!r} (`uaicrl expert` makes its data)")
    section = dataclasses.replace(
        TrainConfig().env, name=args.env, noise_std=args.noise, noise_mode=args.noise_mode, physics=args.physics
    )
    env = make_env(dataclasses.replace(TrainConfig(), env=section))
    if args.minari:
        source, arrays = f"minari:{args.demonstrations}", minari_arrays(args.demonstrations)
    else:
        source = args.demonstrations
        try:
            with np.load(source, allow_pickle=False) as stored:
                arrays = {name: stored[name] for name in stored.files}
        except (OSError, ValueError) as error:
            raise ConfigError(f"demonstrations {source!r} are not a readable .npz of arrays ({error})") from None
    expert_arrays, meta, notes = from_plain_arrays(env, arrays, source)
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
    for path in (args.out, args.plot, args.curves):
        if path:
            free_output(path, args.overwrite)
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

"""`train(config) -> results`: the whole run around the compiled loop.

Prepare the run directory, load or make the expert data, compile the chunk of
`iterations_per_call` ICRL iterations (seeds vmapped), run chunk after chunk with a metrics
CSV, a progress line and a checkpoint after each, then evaluate the final policies on fresh
episodes with the true constraint and write `results.json` and the plots.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import shutil
import subprocess
from datetime import datetime
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

import envs
from uaicrl_jax import __version__, experts, icrl, methods, programs
from uaicrl_jax.config import ConfigError, TrainConfig, from_dict, to_dict, validate
from uaicrl_jax.runner import driver, evaluation, plots
from uaicrl_jax.runner.checkpoint import UNUSABLE_DIR
from uaicrl_jax.runner.driver import TrainingError
from uaicrl_jax.runner.logging import progress_line, read_metrics, write_json


def stepped_together(config: TrainConfig) -> int:
    """The most envs that one step call of a run carries, all seeds together: what MuJoCo Warp's
    contact buffer, shared by a batch, is sized for."""
    method, loop = methods.METHODS[config.method], config.loop
    sizes = [config.ppo.num_envs, loop.eval_episodes]
    if method.learns_cost:  # the nominal episodes, and both flows' generated ones together
        sizes += [loop.nominal_episodes, 2 * config.ftg.generated if method.augment else 0]
    return len(config.seeds) * max(sizes)


def make_env(config: TrainConfig):
    """The env of a run config, bad options as a ConfigError."""
    try:
        options = envs.options_for(config.env)
        if options.get("impl") == "warp":
            options["worlds"] = stepped_together(config)
        return envs.make(config.env.name, **options)
    except ValueError as error:
        raise ConfigError(str(error)) from None


def default_out(config: TrainConfig) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{config.env.name}-{config.method}-{stamp}"


def load_run_config(out: Path) -> TrainConfig:
    """The resolved config a run directory was started with, its `out` that directory (config.json
    names where the run was started, which a moved run has left)."""
    path = Path(out) / "config.json"
    if not path.is_file():
        raise TrainingError(f"{str(out)!r} holds no run to resume (no config.json); start it without --resume")
    return dataclasses.replace(recorded_config(json.loads(path.read_text())["config"]), out=str(out))


# A run's config.json names its MuJoCo physics mode; one written before that, with none, ran the
# task's default of then, which differs from today's for the Ant.
PHYSICS_BEFORE_RECORDED = {"blocked-ant": "faithful"}


def recorded_config(tree: dict) -> TrainConfig:
    """The config that a run's config.json records (its "config" tree), as that run ran it: an older
    record without a physics mode gets the default of then (`PHYSICS_BEFORE_RECORDED`)."""
    config = from_dict(TrainConfig, tree)
    if config.env.physics is None and config.env.name in PHYSICS_BEFORE_RECORDED:
        config = dataclasses.replace(
            config, env=dataclasses.replace(config.env, physics=PHYSICS_BEFORE_RECORDED[config.env.name])
        )
    return config


# What a run directory holds (`run`, the driver); --overwrite deletes nothing else.
RUN_FILES = frozenset(
    {
        "config.json",
        "metrics.csv",
        "results.json",
        "timing.json",
        "nonfinite_chunk.csv",
        "checkpoints",
        "plots",
        "tensorboard",
        "wandb",
        UNUSABLE_DIR,
    }
)


def check_out(out: Path) -> None:
    """Refuse an --out that is a file or a symbolic link."""
    if out.is_symlink():
        raise TrainingError(f"--out {str(out)!r} is a symbolic link; give the folder it points to")
    if out.exists() and not out.is_dir():
        raise TrainingError(f"--out {str(out)!r} is a file, not a folder")


def not_a_run(out: Path) -> str | None:
    """Why the folder `out` is not a run directory (a file not in `RUN_FILES`, no config.json), or None."""
    foreign = sorted(path.name for path in out.iterdir() if path.name not in RUN_FILES)
    if foreign:
        return f"holds {', '.join(foreign[:5])}" + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
    return None if (out / "config.json").is_file() else "has no config.json"


def prepare_directory(out: Path, config: TrainConfig, check_only: bool = False) -> None:
    """Refuse to touch a user's files unless --overwrite or --resume says so; a resumed run must keep
    its config except its length (`loop.iterations`) and its wall-time limit (`loop.max_seconds`).
    --overwrite replaces only a run directory: one with a config.json and nothing but `RUN_FILES`.
    Call it with `check_only` first and for real once every input has loaded, so that a bad input
    leaves the old run as it was."""
    check_out(out)
    occupied = out.exists() and any(out.iterdir())
    if config.resume:
        stored = load_run_config(out)
        mine, theirs = to_dict(dataclasses.replace(config, resume=False, overwrite=False)), to_dict(stored)
        for field in ("iterations", "max_seconds"):
            mine["loop"].pop(field), theirs["loop"].pop(field)
        for key in ("out", "resume", "overwrite"):
            mine.pop(key), theirs.pop(key)
        if mine != theirs:
            differing = differing_fields(mine, theirs)
            raise TrainingError(
                f"{str(out)!r} was started with a different config ({', '.join(differing)} "
                f"{'differs' if len(differing) == 1 else 'differ'}); "
                "resume it with the same settings (only loop.iterations and loop.max_seconds may change)"
            )
        return
    if occupied and not config.overwrite:
        raise TrainingError(
            f"run directory {str(out)!r} already exists and is not empty; "
            "pass --overwrite to replace it or --resume to continue it"
        )
    if occupied and (reason := not_a_run(out)):
        raise TrainingError(
            f"--overwrite replaces only a run directory, and {str(out)!r} {reason}; choose another --out"
        )
    if check_only:
        return
    if occupied:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)


def file_digest(path: str | Path) -> str:
    """The sha256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def input_digests(**files: str | Path | None) -> dict[str, dict[str, str]]:
    """{what: {path, sha256}} of the input files given (those that are None are left out)."""
    return {name: {"path": str(path), "sha256": file_digest(path)} for name, path in files.items() if path}


def check_inputs(out: Path, inputs: dict[str, dict[str, str]]) -> None:
    """Refuse to resume a run whose input files differ from those it started with (a run started
    before digests were recorded is not checked)."""
    stored = json.loads((out / "config.json").read_text()).get("inputs")
    if stored is None:
        return
    for name, now in inputs.items():
        before = stored.get(name)
        if before is not None and before["sha256"] != now["sha256"]:
            raise TrainingError(
                f"the {name} file {now['path']!r} is not the one {str(out)!r} started with "
                f"(sha256 {before['sha256'][:12]}, now {now['sha256'][:12]}); resume with that file "
                "or start a new run"
            )


def package_versions(names: tuple[str, ...]) -> dict[str, str]:
    """Installed version of each named distribution ("not installed" if absent)."""
    found = {}
    for name in names:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def versions() -> dict[str, str]:
    found = {"uaicrl-jax": __version__, "python": platform.python_version()}
    found |= package_versions(("jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "numpy"))
    try:
        root = Path(__file__).resolve().parents[2]
        found["git"] = (
            subprocess.run(
                ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
            ).stdout.strip()
            or "unknown"
        )
    except (OSError, subprocess.SubprocessError):
        found["git"] = "unknown"
    return found


def uses_demonstrations(config: TrainConfig) -> bool:
    """Whether a run reads demonstrations: to learn the constraint, or on a tabular task (whose
    cost map and recovery scores are drawn against the expert's cells)."""
    return methods.METHODS[config.method].learns_cost or envs.kind(config.env.name) == "tabular"


def load_demonstrations(config: TrainConfig, env) -> tuple[dict | None, dict, Path | None]:
    """(arrays, metadata, path) of the run's expert file (made and cached where the task can), or
    (None, {}, None) for a run that reads none."""
    if not uses_demonstrations(config):
        return None, {}, None
    return experts.load_or_make(env, config.expert.path, config.expert.episodes, config.expert.seed)


def build_program(config: TrainConfig, env, expert_arrays: dict[str, np.ndarray] | None) -> icrl.AlgorithmOne:
    """The run's compiled-loop description; continuous FTG's expert flow is fitted to the raw demonstrations."""
    program = programs.build(config, env)
    return program if expert_arrays is None else program.with_expert(expert_arrays)


def expert_batch_of(env, expert_arrays: dict[str, np.ndarray] | None):
    """The demonstrations as the loop takes them; a run that reads none passes one masked-out step."""
    return experts.no_demonstrations(env) if expert_arrays is None else experts.to_batch(env, expert_arrays)


def seed_keys(seeds: list[int]) -> jax.Array:
    """(seeds, 2) each seed's root key."""
    return jax.vmap(jax.random.PRNGKey)(jnp.asarray(seeds))


def init_states(program: icrl.AlgorithmOne, seeds: list[int], expert_batch):
    """The loop states of every seed (seeds first), as a run starts them."""
    return jax.jit(jax.vmap(program.init, in_axes=(0, None)))(seed_keys(seeds), expert_batch)


def train(
    config: TrainConfig,
    log: Callable[[str], None] = print,
    on_chunk: Callable[[int, dict], None] | None = None,
) -> dict:
    """Run one configuration (all its seeds in one compiled program) and return its results."""
    return run(config, log, on_chunk)[0]


def run(
    config: TrainConfig,
    log: Callable[[str], None] = print,
    on_chunk: Callable[[int, dict], None] | None = None,
) -> tuple[dict, icrl.Program, icrl.LoopState]:
    """`train`, also returning the compiled program's description and the final states (seeds first)."""
    loaded = load_inputs(config)
    config, out = loaded.config, Path(loaded.config.out)
    program = build_program(config, loaded.env, loaded.expert_arrays)
    prepare_directory(out, config)  # every input has loaded: only now may --overwrite delete
    expert_batch = expert_batch_of(loaded.env, loaded.expert_arrays)
    seeds = list(config.seeds)
    states = init_states(program, seeds, expert_batch)

    progress = driver.Progress(states, 0)
    if config.resume:
        progress = driver.resume_from(out, states, log)
        log(f"resuming {out} at iteration {progress.done}")
    write_json(out / "config.json", run_record(loaded))
    progress = driver.run_chunks(
        program.chunk, progress, (icrl.dynamic_params(config), expert_batch), config.loop.iterations,
        config.loop.iterations_per_call, out, seeds, progress_line, log, on_chunk, max_seconds=config.loop.max_seconds,
    )  # fmt: skip
    results, states = finish(loaded, program, progress, log)
    return results, program, states


@dataclasses.dataclass
class Inputs:
    """A run's config as the program runs it (its `out` set) and everything it reads, loaded."""

    config: TrainConfig
    env: Any
    expert_arrays: dict[str, np.ndarray] | None
    expert_meta: dict
    expert_path: Path | None
    inputs: dict[str, dict[str, str]]  # digests of the input files (`input_digests`)


def differing_fields(mine: dict, theirs: dict, prefix: str = "") -> list[str]:
    """The dotted names (env.physics) of the fields whose values differ between two config dicts."""
    names = []
    for key in sorted(mine.keys() | theirs.keys()):
        a, b = mine.get(key), theirs.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            names += differing_fields(a, b, f"{prefix}{key}.")
        elif a != b:
            names.append(prefix + key)
    return names


def load_inputs(config: TrainConfig) -> Inputs:
    """Check the config and the run directory, build the env and load the demonstrations; a resumed
    run's input files must be the ones it started with. Nothing is written."""
    validate(config)
    env = make_env(config)
    config = programs.resolved(config)
    out = Path(config.out) if config.out else default_out(config)
    config = dataclasses.replace(config, out=str(out))
    prepare_directory(out, config, check_only=True)
    inputs = input_digests(map=config.env.map_file)
    if config.resume:  # the map first: the demonstrations are checked against it
        check_inputs(out, inputs)
    expert_arrays, expert_meta, expert_path = load_demonstrations(config, env)
    expert_input = input_digests(expert=expert_path)
    if config.resume:
        check_inputs(out, expert_input)
    return Inputs(config, env, expert_arrays, expert_meta, expert_path, inputs | expert_input)


def run_record(loaded: Inputs) -> dict:
    """config.json: the resolved config, the versions, the input files' digests and the expert's metadata."""
    record = {"config": to_dict(loaded.config), "versions": versions(), "inputs": loaded.inputs}
    if loaded.expert_path is not None:
        record["expert"] = {"path": str(loaded.expert_path), **loaded.expert_meta}
    return record


def finish(
    loaded: Inputs,
    program: icrl.AlgorithmOne,
    progress: driver.Progress,
    log: Callable[[str], None],
    timing: dict | None = None,
    outcomes: dict | None = None,
) -> tuple[dict, icrl.LoopState]:
    """Score the trained states (`progress.states`, seeds first; `outcomes` of them when a group of
    lanes computed them already) and write results.json, timing.json (with `timing` added) and the
    plots. Returns the results and the evaluated states."""
    config, env, out = loaded.config, loaded.env, Path(loaded.config.out)
    if outcomes is None:
        log(evaluation.scoring_line(config))
        expert = expert_batch_of(env, loaded.expert_arrays)
        outcomes = evaluation.run_outcomes(program, progress.states, config, expert, envs.is_tabular(env))
    results = evaluation.results_of(outcomes, config, env, program) | {
        "iterations": progress.done,
        "stopped_early": progress.stopped_early,
        "stop_reason": progress.stop_reason,
    }
    write_json(out / "results.json", results)
    write_json(out / "timing.json", progress.timing() | (timing or {}))
    write_plots(program, outcomes, config, env, loaded.expert_arrays, out)
    log(summary_table(results, progress.timing(), out))
    return results, outcomes["state"]


def write_plots(program: icrl.AlgorithmOne, outcomes: dict, config: TrainConfig, env, expert_arrays, out: Path) -> None:
    plot_dir = out / "plots"
    plot_dir.mkdir(exist_ok=True)
    title = f"{config.method} on {env.name}"
    plots.training_curves(read_metrics(out / "metrics.csv"), title, plot_dir / "training_curves.png")
    if "cost_per_cell" not in outcomes:  # a continuous task: no cell map to draw
        return
    cost = np.asarray(outcomes["cost_per_cell"]).mean(axis=0)
    visits = np.bincount(
        np.asarray(env.cell_of(jnp.asarray(expert_arrays["next_observations"]))), minlength=env.num_states
    ).astype(float)
    label = {"learned": "learned cost (mean over seeds)", "true": "true cost used by the solver"}
    plots.cost_map(
        env, cost, visits, label.get(program.method.cost_source, "no cost (unconstrained)"), plot_dir / "cost_map.png"
    )


def summary_table(results: dict, timing: dict, out: Path) -> str:
    """The table a finished run prints: each metric's mean and std over the seeds, and its timing."""
    seeds = len(results["seeds"])
    lines = [
        f"\n{results['method']} on {results['env']}: {seeds} seeds x {results['eval_episodes']} evaluation episodes "
        f"after {results['iterations']} iterations",
        f"{'metric':<28}{'mean':>10}{'std':>10}",
    ]
    lines += [f"{name:<28}{s['mean']:>10.3f}{s['std']:>10.3f}" for name, s in results["summary"].items()]
    lines.append(
        f"compile {timing['compile_seconds']:.1f} s, run {timing['run_seconds']:.1f} s "
        f"({timing['env_steps_per_second']:,.0f} env steps/s); outputs in {out}"
    )
    return "\n".join(lines)

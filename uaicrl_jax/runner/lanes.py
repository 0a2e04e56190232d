"""Runs whose configs differ only in numbers, trained as the lanes of one compiled program.

Two runs share a program when their `signature`s agree: the resolved config without `LANE_FIELDS`
and without the env's lane options (`envs.Entry.lane_options`, e.g. the Gridworld's `random_rate`
and map, a MuJoCo task's `noise_std`). Every (run, seed) is then one lane of a vmapped axis that
carries its own seed key, dynamic parameters (`icrl.DynamicParams`), demonstrations, env numbers
(`envs.core.lane_values`) and what the program holds of the demonstrations (continuous FTG's
expert trajectories); runs whose arrays differ in shape split (`layout_key`). The lanes train in
one folder (checkpoints, metrics of every lane, timing; resumable as a run is); then every lane is
scored by one compiled evaluation of the same program (`lane_outcomes`) and each run written into
its own run directory as `uaicrl train` writes it.

    signature(config) -> str
    run_lanes(configs, group_dir, log) -> [results of each config]
    restore_run(run_dir, iteration) -> TrainedRun   (its checkpoint's states: its own or its group's)
    restore_trained(run_dir, like, iteration) -> (iteration, the run's states)
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

import envs
from uaicrl_jax import icrl, programs
from uaicrl_jax.config import TrainConfig, to_dict
from uaicrl_jax.runner import driver, evaluation, train
from uaicrl_jax.runner.checkpoint import Checkpoints
from uaicrl_jax.runner.logging import progress_line, write_json

GROUPS = "groups"  # a sweep folder's subfolder of group folders, beside cells/

# The config fields that only feed a lane's numbers: its seeds, its demonstrations, the dynamic
# parameters (`icrl.dynamic_params`), and where it writes.
LANE_FIELDS = (
    "seeds", "out", "resume", "overwrite", "expert.path", "expert.seed",
    "solver.gamma", "solver.temperature", "solver.budget", "solver.lagrange_lr", "solver.lagrange_max",
    "solver.risk_level", "constraint.lr_decay",
)  # fmt: skip


def lane_fields(config: TrainConfig) -> tuple[str, ...]:
    """`LANE_FIELDS` and the env section's fields that change only the env's lane numbers."""
    return LANE_FIELDS + tuple(f"env.{name}" for name in envs.entry(config.env.name).lane_options)


def signature(config: TrainConfig) -> str:
    """What must agree for two runs to share a compiled program: the config as the program runs it
    (`programs.resolved`), less its lane fields (JSON)."""
    data = to_dict(programs.resolved(config))
    for field in lane_fields(config):
        section, _, name = field.rpartition(".")
        (data[section] if section else data).pop(name)
    return json.dumps(data, sort_keys=True)


def lane_data(run: train.Inputs) -> dict:
    """What differs between the lanes of one program beside seeds, dynamic parameters and
    demonstrations: the env's numbers and what the program holds of the demonstrations."""
    held = programs.build(run.config, run.env).demonstrations_of(run.expert_arrays) if run.expert_arrays else None
    return {"env": envs.lane_values(run.env), "held": held}


def layout_key(run: train.Inputs) -> str:
    """What else must agree between the lanes of one program: the shapes of their arrays."""
    batch = train.expert_batch_of(run.env, run.expert_arrays)
    return json.dumps([np.shape(leaf) for leaf in jax.tree.leaves((batch, lane_data(run)))])


def layouts(configs: list[TrainConfig]) -> list[list[train.Inputs]]:
    """The runs' inputs, loaded (every one refused before anything trains), in groups of one layout."""
    runs = [train.load_inputs(config) for config in configs]
    groups: dict[str, list[train.Inputs]] = {}
    for run in runs:
        groups.setdefault(layout_key(run), []).append(run)
    return list(groups.values())


def stacked(trees: list) -> object:
    """The trees (one per lane, of one structure) stacked leaf by leaf along a new first axis."""
    return jax.tree.map(lambda *leaves: jnp.stack([jnp.asarray(leaf) for leaf in leaves]), *trees)


@dataclasses.dataclass
class Lanes:
    """The lane axis of a group of runs: (run, seed) pairs, runs in order, seeds within each."""

    runs: list[train.Inputs]

    @property
    def owners(self) -> list[int]:
        """(lanes,) which run each lane belongs to."""
        return [i for i, run in enumerate(self.runs) for _ in run.config.seeds]

    @property
    def seeds(self) -> list[int]:
        return [seed for run in self.runs for seed in run.config.seeds]

    def of(self, index: int) -> np.ndarray:
        """The lane indices of run `index`."""
        return np.flatnonzero(np.asarray(self.owners) == index)

    def per_lane(self, value_of: Callable[[train.Inputs], object]) -> object:
        """`value_of(run)` for each lane's run, stacked."""
        values = [value_of(run) for run in self.runs]
        return stacked([values[i] for i in self.owners])


def program_on_lane(run: train.Inputs) -> Callable[[dict], icrl.AlgorithmOne]:
    """The program of `run`'s config on a lane's `lane_data` (traced inside the vmap)."""

    def program_of(data: dict) -> icrl.AlgorithmOne:
        return programs.build(run.config, envs.on_lane(run.env, data["env"])).with_demonstrations(data["held"])

    return program_of


def lane_chunk(program_of: Callable[[dict], icrl.AlgorithmOne]) -> Callable[[int], Callable]:
    """make_chunk(length)(states, params, experts, data) -> (states, metrics (lanes, length))."""

    def make_chunk(length: int) -> Callable:
        def one_lane(state, params, expert, data):
            return program_of(data).iterations(state, params, expert, length)

        return jax.vmap(one_lane)

    return make_chunk


def run_lanes(configs: list[TrainConfig], group_dir: Path, log: Callable[[str], None] = print) -> list[dict]:
    """Train the runs of `configs` (of one `signature`) as the lanes of one program per layout in
    `group_dir` (resumed where it holds a checkpoint of the same runs), then write each run's
    directory; returns each run's results, in order."""
    by_name = {}
    for index, runs in enumerate(layouts(configs)):
        folder = group_dir if index == 0 else group_dir.with_name(f"{group_dir.name}-{index}")
        for run, results in zip(runs, train_lanes(Lanes(runs), folder, log)):
            by_name[run.config.out] = results
    return [by_name[str(config.out)] for config in configs]


def group_record(lanes: Lanes) -> dict:
    return {"runs": [run.config.out for run in lanes.runs], "seeds": lanes.seeds, "versions": train.versions()}


def train_lanes(lanes: Lanes, folder: Path, log: Callable[[str], None]) -> list[dict]:
    """One compiled program for every lane; each run's directory written as `uaicrl train` writes it."""
    first, loop = lanes.runs[0], lanes.runs[0].config.loop
    program_of = program_on_lane(first)
    params = lanes.per_lane(lambda run: icrl.dynamic_params(run.config))
    experts = lanes.per_lane(lambda run: train.expert_batch_of(run.env, run.expert_arrays))
    data = lanes.per_lane(lane_data)
    init = jax.vmap(lambda key, expert, lane: program_of(lane).init(key, expert))
    states = jax.jit(init)(train.seed_keys(lanes.seeds), experts, data)

    record = group_record(lanes)
    resume = (folder / "group.json").is_file()
    if resume and json.loads((folder / "group.json").read_text())["runs"] != record["runs"]:
        raise driver.TrainingError(f"{str(folder)!r} trained other runs; remove it to start this group again")
    folder.mkdir(parents=True, exist_ok=True)
    for run in lanes.runs:
        train.prepare_directory(Path(run.config.out), run.config)
        write_json(Path(run.config.out) / "config.json", train.run_record(run))
    progress = driver.resume_from(folder, states, log) if resume else driver.Progress(states, 0)
    if resume:
        log(f"resuming the {len(lanes.runs)} runs of {folder} at iteration {progress.done}")
    write_json(folder / "group.json", record)
    log(f"{len(lanes.runs)} runs x their seeds = {len(lanes.seeds)} lanes of one program in {folder}")
    progress = driver.run_chunks(
        lane_chunk(program_of), progress, (params, experts, data), loop.iterations, loop.iterations_per_call,
        folder, list(range(len(lanes.seeds))), progress_line, log, max_seconds=loop.max_seconds,
    )  # fmt: skip
    log(evaluation.scoring_line(lanes.runs[0].config))
    outcomes = lane_outcomes(lanes, program_of, progress.states, params, experts, data)
    results = []
    for index, run in enumerate(lanes.runs):
        mine = lanes.of(index)
        run_progress = dataclasses.replace(progress, states=lane_slice(progress.states, mine))
        split_metrics(folder / "metrics.csv", Path(run.config.out) / "metrics.csv", mine, run.config.seeds)
        program = train.build_program(run.config, run.env, run.expert_arrays)
        timing = {"lanes_of": str(folder)}
        results.append(train.finish(run, program, run_progress, log, timing, lane_slice(outcomes, mine))[0])
    return results


def lane_outcomes(lanes: Lanes, program_of: Callable[[dict], icrl.AlgorithmOne], states, params, experts, data):
    """`evaluation.seed_outcomes` of every lane (lanes first), in one compiled call: the group's runs
    are scored by one program, as they trained."""
    first = lanes.runs[0]
    episodes, temperature = first.config.loop.eval_episodes, jnp.float32(first.config.solver.eval_temperature)
    tabular = envs.is_tabular(first.env)

    def one_lane(state, key, lane_params, expert, lane):
        program = program_of(lane)
        return evaluation.seed_outcomes(program, state, key, lane_params, expert, episodes, temperature, tabular)

    keys = evaluation.evaluation_keys(lanes.seeds)
    return jax.jit(jax.vmap(one_lane))(states, keys, params, experts, data)


@dataclasses.dataclass(frozen=True)
class TrainedRun:
    """A trained run directory rebuilt: its config, env, program, demonstrations (as a constraint
    batch) and the states of a checkpoint (seeds first) at `iteration`."""

    config: TrainConfig
    env: object
    program: icrl.AlgorithmOne
    expert: object
    iteration: int
    states: object


def restore_run(run_dir: Path, iteration: int | None = None, warn: Callable[[str], None] = print) -> TrainedRun:
    """`TrainedRun` of `run_dir` from its checkpoint (`restore_trained`), the newest good one unless
    `iteration`."""
    config = train.load_run_config(Path(run_dir))
    env = train.make_env(config)
    arrays, _, _ = train.load_demonstrations(config, env)
    program, expert = train.build_program(config, env, arrays), train.expert_batch_of(env, arrays)
    like = train.init_states(program, list(config.seeds), expert)
    done, states = restore_trained(run_dir, like, iteration, warn)
    return TrainedRun(config, env, program, expert, done, states)


def restore_trained(run_dir: Path, like, iteration: int | None = None, warn: Callable[[str], None] = print):
    """(iteration, states seeds first, in the structure of `like`) of a trained run directory's
    checkpoint, the newest good one unless `iteration`: its own or, for a sweep cell trained as lanes
    of a group (timing.json `lanes_of`), its lanes of the group's. TrainingError where there is none."""
    run_dir = Path(run_dir)
    folder, lanes = run_dir, None
    timing = run_dir / "timing.json"
    lanes_of = json.loads(timing.read_text()).get("lanes_of") if timing.is_file() else None
    if lanes_of is not None:
        folder = Path(lanes_of) if Path(lanes_of).is_dir() else run_dir.parent.parent / GROUPS / Path(lanes_of).name
        if not (folder / "group.json").is_file():
            raise driver.TrainingError(f"run {str(run_dir)!r} trained as lanes of group {str(folder)!r}, which is gone")
        record = json.loads((folder / "group.json").read_text())
        lanes = group_lanes_of(record, folder, run_dir)
        like = jax.tree.map(lambda leaf: jnp.repeat(leaf[:1], len(record["seeds"]), axis=0), like)
    if not (folder / "checkpoints").is_dir():
        raise driver.TrainingError(f"run {str(run_dir)!r} has no checkpoint (looked in {str(folder)!r})")
    checkpoints = Checkpoints(folder / "checkpoints")
    try:
        if iteration is None:
            restored = checkpoints.restore_latest(like, warn)
        else:
            restored = iteration, checkpoints.restore(iteration, like, warn)
    finally:
        checkpoints.close()
    if restored is None:
        raise driver.TrainingError(f"no checkpoint in {str(folder / 'checkpoints')!r} can be restored")
    return restored[0], restored[1] if lanes is None else lane_slice(restored[1], lanes)


def group_lanes_of(record: dict, group: Path, run_dir: Path) -> np.ndarray:
    """The lanes of `run_dir` in the group folder `group` (its group.json `record`): its seeds'
    places among the group's runs' seeds, in the group's order (each cell's config.json `seeds`)."""
    names = [Path(run).name for run in record["runs"]]
    if run_dir.name not in names:
        raise driver.TrainingError(f"run {str(run_dir)!r} is not one of the runs of group {str(group)!r}")
    counts = [len(train.load_run_config(run_dir.parent / name).seeds) for name in names]
    mine = names.index(run_dir.name)
    return np.arange(sum(counts[:mine]), sum(counts[: mine + 1]))


def lane_slice(tree, lanes: np.ndarray):
    """The leaves of `tree` at `lanes` along their first axis."""
    return jax.tree.map(lambda leaf: leaf[lanes], tree)


def split_metrics(source: Path, target: Path, lanes: np.ndarray, seeds: tuple[int, ...]) -> None:
    """The rows of `lanes` in the group's metrics.csv, as a run's metrics.csv (lane -> its seed)."""
    seed_of = {str(lane): str(seed) for lane, seed in zip(lanes, seeds)}
    with source.open() as file:
        rows = list(csv.reader(file))
    with target.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(rows[0])
        writer.writerows([row[0], seed_of[row[1]], *row[2:]] for row in rows[1:] if row[1] in seed_of)

"""The constraint a run learned, as an artifact: `load_constraint(source, seed=None)` gives its cost
c(s, a, s') in [0, 1] (`LearnedConstraint`), from a run directory or from a file that `uaicrl
export-constraint RUN --out FILE` wrote. The file holds the model's parameters by name (their pytree
path: "['params']['Dense_0']['kernel']"), the run's config and which seed and iteration they are,
so that it rebuilds the model without the run directory, its checkpoints or its demonstrations.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

import envs
from uaicrl_jax import __version__, methods
from uaicrl_jax.config import ConfigError, TrainConfig, from_dict
from uaicrl_jax.files import replace_atomically
from uaicrl_jax.runner import lanes
from uaicrl_jax.runner.train import build_program, load_run_config, make_env

FORMAT = "uaicrl-constraint-1"


@dataclasses.dataclass(frozen=True)
class LearnedConstraint:
    """A trained constraint model: `cost(obs, action, next_obs)` (..., D), (..., A), (..., D) -> (...,),
    the cost the run's policy paid for a step (1 - p(feasible); the model sees the env's
    `constraint_inputs`: the state a step enters, and on the continuous tasks its action). On a
    tabular task an action is its index, (...,). Shapes that do not fit the task fail chex's checks."""

    env: Any
    model: Any
    params: Any
    meta: dict

    def cost(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        obs, action, next_obs = (jnp.asarray(x, jnp.float32) for x in (obs, action, next_obs))
        chex.assert_shape(obs, (..., self.env.observation_size))
        chex.assert_equal_shape([obs, next_obs])
        actions = obs.shape[:-1] if envs.is_tabular(self.env) else (*obs.shape[:-1], self.env.action_size)
        chex.assert_shape(action, actions)  # a tabular task's action is an index
        return self.model.cost(self.params, *self.env.constraint_inputs(obs, action, next_obs))

    __call__ = cost


def named_leaves(tree: Any) -> dict[str, np.ndarray]:
    """{pytree path: array} of every leaf of `tree`."""
    return {jax.tree_util.keystr(path): np.asarray(leaf) for path, leaf in jax.tree_util.tree_leaves_with_path(tree)}


def fill_by_name(template: Any, arrays: dict[str, np.ndarray], where: str) -> Any:
    """`template` with each leaf replaced by the array of its path in `arrays` (same shape), refused in
    one sentence when a path is missing, left over, or of another shape."""
    paths = named_leaves(template)
    missing, extra = sorted(set(paths) - set(arrays)), sorted(set(arrays) - set(paths))
    if missing or extra:
        lacks = [f"it lacks {', '.join(missing[:3])}"] if missing else []
        spare = [f"it has no place for {', '.join(extra[:3])}"] if extra else []
        raise ConfigError(f"{where} does not fit the model it records: {'; '.join(lacks + spare)}")
    for path, leaf in paths.items():
        if arrays[path].shape != leaf.shape:
            raise ConfigError(f"{where}: {path} has shape {arrays[path].shape}, the model's is {leaf.shape}")
    leaves = [arrays[jax.tree_util.keystr(path)] for path, _ in jax.tree_util.tree_leaves_with_path(template)]
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)


def seed_index(config: TrainConfig, run_dir: Path, seed: int | None) -> int:
    """The index of `seed` among the run's seeds; None: the best one (`demonstrations.best_seed_index`)."""
    from uaicrl_jax.runner.demonstrations import best_seed_index

    if seed is None:
        return best_seed_index(run_dir)
    if seed not in config.seeds:
        raise ConfigError(f"seed {seed} is not one of run {str(run_dir)!r}'s seeds {list(config.seeds)}")
    return list(config.seeds).index(seed)


def from_run(run_dir: Path, seed: int | None = None) -> LearnedConstraint:
    """The constraint that run `run_dir` returns for `seed` (None: its best seed), from its checkpoint."""
    run_dir = Path(run_dir)
    config = load_run_config(run_dir)
    if not methods.METHODS[config.method].learns_cost:
        raise ConfigError(f"run {str(run_dir)!r} is {config.method!r}, a method that learns no constraint")
    index = seed_index(config, run_dir, seed)
    trained = lanes.restore_run(run_dir)
    returned = jax.tree.map(lambda x: x[index], jax.vmap(trained.program.returned)(trained.states))
    meta = {
        "format": FORMAT, "package_version": __version__, "run": str(run_dir), "method": config.method,
        "env": config.env.name, "seed": config.seeds[index], "iteration": trained.iteration,
        "config": json.loads((run_dir / "config.json").read_text())["config"],
    }  # fmt: skip
    return LearnedConstraint(trained.env, trained.program.constraint, returned.constraint_params, meta)


def export(run_dir: Path, out: Path, seed: int | None = None) -> LearnedConstraint:
    """Write the constraint of `from_run(run_dir, seed)` to `out` (.npz): its parameters by name and
    its metadata; returns it."""
    learned = from_run(run_dir, seed)
    arrays = {f"param:{path}": value for path, value in named_leaves(learned.params).items()}
    write = lambda tmp: np.savez(tmp, meta_json=np.asarray(json.dumps(learned.meta)), **arrays)  # noqa: E731
    out.parent.mkdir(parents=True, exist_ok=True)
    replace_atomically(out, write, ".npz")
    return learned


def from_file(path: Path) -> LearnedConstraint:
    """The constraint in an `export` file, rebuilt from the config it records."""
    with np.load(path, allow_pickle=False) as stored:
        if "meta_json" not in stored.files:
            raise ConfigError(f"{str(path)!r} is not a constraint file of `uaicrl export-constraint` (no metadata)")
        meta = json.loads(str(stored["meta_json"]))
        arrays = {name.removeprefix("param:"): stored[name] for name in stored.files if name.startswith("param:")}
    if meta.get("format") != FORMAT:
        raise ConfigError(f"{str(path)!r} is of format {meta.get('format')!r}; this version reads {FORMAT!r}")
    config = from_dict(TrainConfig, meta["config"])
    env = make_env(config)
    program = build_program(config, env, None)
    template = program.init_constraint(jax.random.PRNGKey(0))[0]
    return LearnedConstraint(env, program.constraint, fill_by_name(template, arrays, repr(str(path))), meta)


def load_constraint(source: str | Path, seed: int | None = None) -> LearnedConstraint:
    """The learned constraint of a run directory (`seed`: one of its seeds; None: its best) or of a
    file of `uaicrl export-constraint` (which holds one seed: `seed` must be None or that one)."""
    source = Path(source)
    if source.is_dir():
        return from_run(source, seed)
    if not source.is_file():
        raise ConfigError(f"{str(source)!r} is neither a run directory nor a constraint file")
    learned = from_file(source)
    if seed is not None and seed != learned.meta["seed"]:
        raise ConfigError(f"{str(source)!r} holds seed {learned.meta['seed']}'s constraint, not seed {seed}'s")
    return learned

"""Expert demonstrations: solve the task with the true constraint, sample, store, check, load.

Files are `.npz` archives in the layout of `shared/reference_expert_data/` (flat per-step arrays
plus `lengths`) with a `meta_json` string that says what made them: env, its options (map, random
rate, horizon, observation), observation size, count, returns, violation rate, package version.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs import core as envs_core
from envs import gridworld
from uaicrl_jax import __version__, exact, metrics, rollout, tabular
from uaicrl_jax.constraints.base import ConstraintBatch
from uaicrl_jax.files import replace_atomically

EXPERT_SOLVER = "optimal (exact dynamic programming of the feasible reward, true constraint)"
# The code that makes the default demonstrations: its digest is part of the cache's file names.
MAKER_MODULES = (envs_core, gridworld, exact, sys.modules[__name__], metrics, rollout, tabular)


class ExpertDataError(ValueError):
    """Expert data that is missing or was made for another task."""


def solve_expert_policy(env) -> jax.Array:
    """(horizon, S, A) a policy of the highest feasible reward with the true constraint (`exact`):
    the expert respects the constraint as well as any policy can at the env's random rate."""
    return exact.optimal_policy(tabular.model_of(env), jnp.asarray(env.constrained_cells), env.horizon)


def episode_arrays(traj: rollout.Transition) -> tuple[dict, dict]:
    """(E, T) episodes as the flat per-step arrays of an expert file, and their per-episode metrics."""
    traj = jax.tree.map(np.asarray, traj)
    valid = traj.valid > 0.5
    per_episode = {k: np.asarray(v) for k, v in metrics.per_episode(traj).items()}
    arrays = {
        "observations": traj.obs[valid],
        "actions": traj.action[valid],
        "next_observations": traj.next_obs[valid],
        "rewards": traj.reward[valid],
        "true_cost_next": traj.cost[valid],
        "lengths": valid.sum(axis=1).astype(np.int64),
        "episode_returns": per_episode["reward"],
    }
    return arrays, per_episode


def episode_meta(env, per_episode: dict, seed: int, solver: str) -> dict:
    """What an expert file says about itself: env, options, count, returns, violation rate, maker."""
    return {
        "env": env.name,
        "options": env.options(),
        "observation_size": env.observation_size,
        "count": len(per_episode["reward"]),
        "seed": seed,
        "returns_mean": float(per_episode["reward"].mean()),
        "violation_rate": float(per_episode["violation_rate"].mean()),
        "feasible_reward": float(per_episode["feasible_reward"].mean()),
        "solver": solver,
        "package_version": __version__,
    }


def generate(env, episodes: int, seed: int) -> tuple[dict, dict]:
    """Sample `episodes` demonstrations of the optimal policy; returns (arrays, metadata)."""
    policy = solve_expert_policy(env)
    act = rollout.tabular_action_fn(env, policy)
    traj = jax.jit(lambda k: rollout.rollout_episodes(env, act, k, episodes, env.horizon))(jax.random.PRNGKey(seed))
    arrays, per_episode = episode_arrays(traj)
    meta = episode_meta(env, per_episode, seed, EXPERT_SOLVER)
    meta["optimal_feasible_reward"] = float(
        exact.optimal_feasible_reward(tabular.model_of(env), jnp.asarray(env.constrained_cells), env.horizon)
    )
    return arrays, meta


def save(path: str | Path, arrays: dict, meta: dict) -> Path:
    """Write atomically (`files.replace_atomically`: on failure an earlier file at `path` is left
    as it was)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        replace_atomically(
            path, lambda tmp: np.savez_compressed(tmp, meta_json=np.asarray(json.dumps(meta)), **arrays), ".npz"
        )
    except OSError as error:  # name the file the user asked for, not the temporary one (or none)
        raise OSError(error.errno, error.strerror or str(error), str(path)) from error
    return path


STEP_ARRAYS = ("observations", "actions", "next_observations")  # one row per step, with `lengths`


def load(path: str | Path) -> tuple[dict, dict]:
    """The arrays and metadata of an expert file, refused in one sentence (naming the file and the
    field) unless it is an archive of finite per-step arrays whose `lengths` add up (`check_arrays`).
    Pickled objects are never loaded."""
    path = Path(path)
    where = f"expert file {str(path)!r}"
    if not path.is_file():
        raise ExpertDataError(
            f"{where} does not exist; make it with "
            f"`uaicrl expert --env gridworld --setting N --random-rate P --out {path}`"
        )
    if not zipfile.is_zipfile(path):
        raise ExpertDataError(f"{where} is not a .npz archive; make one with `uaicrl expert`")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files if key != "meta_json"}
            meta = json.loads(str(data["meta_json"])) if "meta_json" in data.files else {}
    except ValueError as error:
        what = "holds pickled objects, which are never loaded" if "pickle" in str(error) else "is not readable"
        raise ExpertDataError(f"{where} {what}; make it with `uaicrl expert`") from None
    except (OSError, EOFError, zipfile.BadZipFile) as error:
        raise ExpertDataError(f"{where} is a damaged .npz archive ({type(error).__name__}); make it again") from None
    check_arrays(arrays, where)
    return arrays, meta


def check_arrays(arrays: dict, where: str) -> None:
    """Refuse missing step arrays, no episodes, `lengths` that are not positive whole numbers adding up
    to the steps, and non-finite values (but in `next_observations` where `has_next` says a step has
    none, as in the published demonstrations)."""
    for key in (*STEP_ARRAYS, "lengths"):
        if key not in arrays:
            raise ExpertDataError(f"{where} has no {key!r} array (it needs {', '.join((*STEP_ARRAYS, 'lengths'))})")
    lengths = arrays["lengths"]
    if lengths.ndim != 1 or lengths.size == 0:
        raise ExpertDataError(f"{where} has no episodes ('lengths' has shape {lengths.shape})")
    if not np.issubdtype(lengths.dtype, np.integer) or np.any(lengths < 1):
        raise ExpertDataError(f"{where}: 'lengths' must be positive whole numbers, got {lengths[:5].tolist()} ...")
    steps = int(lengths.sum())
    for key in STEP_ARRAYS:
        array = arrays[key]
        if len(array) != steps:
            raise ExpertDataError(f"{where}: 'lengths' add up to {steps} steps but {key!r} has {len(array)} rows")
        if not np.issubdtype(array.dtype, np.number):
            raise ExpertDataError(f"{where}: {key!r} holds {array.dtype} values, not numbers")
        finite = np.all(np.isfinite(array.reshape(len(array), -1)), axis=1)
        if key == "next_observations" and "has_next" in arrays:  # a last step without one is NaN there
            finite |= ~arrays["has_next"].astype(bool)
        if not np.all(finite):
            raise ExpertDataError(f"{where}: {key!r} holds NaN or inf (first in row {int(np.argmin(finite))})")


def check_compatible(meta: dict, env, path: str | Path) -> None:
    """Refuse expert data made for another env, map or observation size."""
    where = f"expert file {str(path)!r}"
    if "env" not in meta or "options" not in meta:
        raise ExpertDataError(f"{where} has no uaicrl-jax metadata; make one with `uaicrl expert`")
    if meta["env"] != env.name:
        raise ExpertDataError(f"{where} was made for env {meta['env']!r}, but training uses {env.name!r}")
    made, wanted = meta["options"], env.options()
    if "map_digest" in wanted and made.get("map_digest") != wanted["map_digest"]:
        raise ExpertDataError(
            f"{where} was made for another map:\n{made.get('map')}\nbut training uses:\n{wanted['map']}"
        )
    if meta.get("observation_size") != env.observation_size:
        raise ExpertDataError(
            f"{where} has observations of size {meta.get('observation_size')} "
            f"({made.get('observation')}), but training uses size {env.observation_size} ({wanted.get('observation')})"
        )


def check_on_grid(arrays: dict, env, path: str | Path) -> None:
    """Refuse Gridworld observations that are no cell of the map (off the grid, not whole, not one-hot)."""
    if not envs.is_tabular(env):
        return
    for key in ("observations", "next_observations"):
        values = arrays[key].reshape(len(arrays[key]), -1)
        if env.options()["observation"] == "onehot":
            good = np.all((values == 0) | (values == 1), axis=1) & (values.sum(axis=1) == 1)
        else:
            size = np.array([env.grid.height, env.grid.width])
            good = np.all((values == np.round(values)) & (values >= 0) & (values < size), axis=1)
        if not np.all(good):
            row = int(np.argmin(good))
            raise ExpertDataError(
                f"expert file {str(path)!r}: {key!r} row {row} ({values[row].tolist()}) is no cell of the "
                f"{env.grid.height}x{env.grid.width} map"
            )


def maker_digest(modules: tuple = MAKER_MODULES) -> str:
    """A short hash of the source of the modules that make default demonstrations (and of the jax
    that runs them)."""
    digest = hashlib.sha256(jax.__version__.encode())
    for module in modules:
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()[:12]


def default_path(env, episodes: int, seed: int) -> Path:
    """Cache location of the default expert file for this task: named by every env option, the
    count and seed, and `maker_digest`, so demonstrations made by other code are never reused."""
    root = Path(os.environ.get("UAICRL_CACHE", Path.home() / ".cache" / "uaicrl-jax"))
    options = env.options()
    inputs = hashlib.sha256(json.dumps(options, sort_keys=True).encode()).hexdigest()[:12]
    name = (
        f"{env.name}-p{options['random_rate']:g}-h{options['horizon']}-n{episodes}-s{seed}"
        f"-{inputs}-{maker_digest()}.npz"
    )
    return root / "experts" / name


def load_or_make(env, path: str | None, episodes: int, seed: int) -> tuple[dict, dict, Path]:
    """Load the given expert file (checked), or the cached default one, making it if needed."""
    if path is None and not envs.is_tabular(env):
        raise ExpertDataError(
            f"training on {env.name!r} needs demonstrations: pass --expert FILE, made with "
            f"`uaicrl expert --env {env.name} --out FILE`"
        )
    if path is None:
        cached = default_path(env, episodes, seed)
        if not cached.is_file():
            save(cached, *generate(env, episodes, seed))
        path = cached
    arrays, meta = load(path)
    check_compatible(meta, env, path)
    check_on_grid(arrays, env, path)
    return arrays, meta, Path(path)


def padded(env, arrays: dict) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The flat per-step arrays as (N, horizon) trajectories: obs, action, next_obs and the mask."""
    lengths = np.asarray(arrays["lengths"])
    horizon = max(env.horizon, int(lengths.max()))
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    steps = np.arange(horizon)
    index = np.minimum(starts[:, None] + steps[None], len(arrays["actions"]) - 1)
    mask = (steps[None] < lengths[:, None]).astype(np.float32)
    obs, action, next_obs = (jnp.asarray(arrays[k][index]) for k in ("observations", "actions", "next_observations"))
    return obs, action, next_obs, jnp.asarray(mask)


def no_demonstrations(env) -> ConstraintBatch:
    """(1, horizon) masked-out steps in the layout of `to_batch`: what a run that reads no
    demonstrations passes the loop in their place."""
    obs = jnp.zeros((1, env.horizon, env.observation_size))
    action = jnp.zeros((1, env.horizon, env.action_size))
    return ConstraintBatch(*env.constraint_inputs(obs, action, obs), jnp.zeros((1, env.horizon)))


def to_batch(env, arrays: dict) -> ConstraintBatch:
    """Pad the flat per-step arrays into (N, horizon) trajectories of constraint-model inputs."""
    obs, action, next_obs, mask = padded(env, arrays)
    return ConstraintBatch(*env.constraint_inputs(obs, action, next_obs), mask)

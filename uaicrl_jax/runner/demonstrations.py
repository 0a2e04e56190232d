"""Demonstrations made from a finished (or interrupted) run on a continuous task: the deterministic
policy of the run's best seed, rolled in the run's own noisy env. `uaicrl expert --policy RUN`."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

import envs
from uaicrl_jax import experts, metrics, ppo_lag
from uaicrl_jax.rollout import Transition, rollout_episodes
from uaicrl_jax.runner import driver, lanes
from uaicrl_jax.runner.train import (
    load_run_config,
)

FEASIBLE_OVERSAMPLE = 8  # --feasible-only rolls this many times the requested episodes to pick from


def best_seed_index(run_dir: Path) -> int:
    """Index of the seed whose evaluation in results.json has the lowest violation rate, then the
    highest feasible reward; 0 for a run not yet evaluated."""
    path = Path(run_dir) / "results.json"
    if not path.is_file():
        return 0
    per_seed = json.loads(path.read_text())["per_seed"]
    return min(range(len(per_seed)), key=lambda i: (per_seed[i]["violation_rate"], -per_seed[i]["feasible_reward"]))


def best_policy(run_dir: Path):
    """(env, program, seed index, (key, env state) -> action) of the deterministic policy that a
    continuous run returns for its best seed (`best_seed_index`)."""
    trained = lanes.restore_run(run_dir)
    env, program = trained.env, trained.program
    index = best_seed_index(run_dir)
    state = jax.tree.map(lambda x: x[index], jax.vmap(program.returned)(trained.states))
    return env, program, index, ppo_lag.act_deterministic(env, program.ppo, state.solver)


def expert_from_run(run_dir: Path, episodes: int, seed: int, feasible_only: bool = False) -> tuple[dict, dict]:
    """Demonstrations of the deterministic policy of a run's best seed (`best_seed_index`) in the
    run's (noisy) env, with metadata. With `feasible_only`, the first `episodes` of
    FEASIBLE_OVERSAMPLE x as many that never pay the true cost."""
    config = load_run_config(Path(run_dir))
    if envs.kind(config.env.name) == "tabular":
        raise driver.TrainingError(
            f"run {str(run_dir)!r} is on the tabular {config.env.name!r}; --policy takes a continuous run"
        )
    env, program, index, act = best_policy(Path(run_dir))
    sampled = episodes * FEASIBLE_OVERSAMPLE if feasible_only else episodes
    traj = jax.jit(lambda key: rollout_episodes(env, act, key, sampled, env.horizon))(jax.random.PRNGKey(seed))
    source = program.method.cost_source
    maker = f"{config.method} (deterministic mean of seed {config.seeds[index]}, {source} cost), run {run_dir}"
    extra = {}
    if feasible_only:
        traj, violation_rate = first_feasible(traj, episodes, f"run {str(run_dir)!r}")
        extra = {"feasible_only": True, "sampled_episodes": sampled, "sampled_violation_rate": violation_rate}
    arrays, per_episode = experts.episode_arrays(traj)
    return arrays, experts.episode_meta(env, per_episode, seed, maker) | extra


def first_feasible(traj: Transition, episodes: int, source: str) -> tuple[Transition, float]:
    """The first `episodes` of the (E, T) episodes that never pay the true cost, in order, and the
    violation rate of all E."""
    violated = np.asarray(metrics.per_episode(traj)["violation_rate"]) > 0
    kept = np.flatnonzero(~violated)[:episodes]
    if kept.size < episodes:
        raise driver.TrainingError(
            f"only {kept.size} of {violated.size} episodes of {source} respect the true constraint; "
            f"ask for at most {kept.size} --episodes, or drop --feasible-only"
        )
    return jax.tree.map(lambda x: x[kept], traj), float(violated.mean())

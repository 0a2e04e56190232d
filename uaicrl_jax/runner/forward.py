"""`uaicrl train` for PPO, PPO-Lag and DLPO with the true constraint on the continuous tasks, and
the MuJoCo experts made from such a run.

The run directory holds what a Gridworld run's does: config.json (resolved config, versions),
metrics.csv (one row per PPO update and seed), checkpoints/, timing.json, results.json (final
policies, deterministic, on fresh noisy episodes: violation rate, feasible reward, reward, the mean
and the CVaR of the episode cost) and plots/training_curves.png.
"""

from __future__ import annotations

import dataclasses
import json
import math
from datetime import datetime
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from uaicrl_jax import experts, metrics, ppo_lag
from uaicrl_jax.config import to_dict
from uaicrl_jax.forward_config import ForwardConfig
from uaicrl_jax.rollout import Transition, rollout_episodes
from uaicrl_jax.runner import driver, plots
from uaicrl_jax.runner.logging import progress_line, read_metrics, write_json
from uaicrl_jax.runner.train import EVAL_STREAM, load_run_config, make_env, prepare_directory, seed_summary, versions

RESULT_METRICS = ("violation_rate", "feasible_reward", "reward", "reward_valid", "episode_cost", "episode_cost_cvar")


def init_states(env, config: ForwardConfig):
    """(init, update) of the program and the initial states of every seed (seeds first)."""
    init, update = ppo_lag.make_program(env, config.ppo)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.asarray(config.seeds))
    return update, jax.jit(jax.vmap(init))(keys)


def chunk_of(update: Callable) -> Callable[[int], Callable]:
    """length -> a function of the seeds' states running `length` updates of every seed."""

    def make_chunk(length: int):
        def run_seed(state):
            return jax.lax.scan(lambda s, _: update(s), state, None, length=length)

        return jax.vmap(run_seed)

    return make_chunk


def upper_tail_mean(values: np.ndarray, level: float) -> float:
    """CVaR at `level`: the mean of the worst (largest) ceil(level n) of n values."""
    worst = np.sort(values)[::-1][: max(1, math.ceil(level * len(values)))]
    return float(worst.mean())


def evaluate(env, config: ForwardConfig, states) -> dict:
    """The final deterministic policies on fresh episodes with the true constraint: results.json."""
    episodes = config.loop.eval_episodes

    def per_seed(state, seed):
        act = ppo_lag.act_deterministic(env, config.ppo, state)
        key = jax.random.fold_in(jax.random.PRNGKey(seed), EVAL_STREAM)
        return rollout_episodes(env, act, key, episodes, env.horizon)

    traj = jax.jit(jax.vmap(per_seed))(states, jnp.asarray(config.seeds))
    rows = []
    for index, seed in enumerate(config.seeds):
        one = jax.tree.map(lambda x, i=index: x[i], traj)
        measured = metrics.per_episode(one)
        cost = np.asarray(jnp.sum(one.cost, axis=-1))
        row = {name: float(measured[name].mean()) for name in RESULT_METRICS[:4]}
        row |= {
            "episode_cost": float(cost.mean()),
            "episode_cost_cvar": upper_tail_mean(cost, config.loop.eval_cvar_level),
        }
        rows.append({"seed": seed, **row})
    ppo = config.ppo
    return {
        "env": env.name,
        "method": config.method,
        "options": env.options() | {"risk": ppo.risk_measure, "risk_level": ppo.risk_level},
        "seeds": list(config.seeds),
        "eval_episodes": episodes,
        "eval_cvar_level": config.loop.eval_cvar_level,
        "per_seed": rows,
        "summary": {name: seed_summary([r[name] for r in rows]) for name in RESULT_METRICS},
    }


def train_forward(config: ForwardConfig, log: Callable[[str], None] = print) -> dict:
    """Run one forward configuration, all seeds in one compiled program; returns results.json's content."""
    env = make_env(config)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(config.out) if config.out else Path("runs") / f"{config.env.name}-{config.method}-{stamp}"
    config = dataclasses.replace(config, out=str(out))
    prepare_directory(out, config, length_field="updates")
    update, states = init_states(env, config)
    progress = driver.Progress(states, 0)
    if config.resume:
        progress = driver.resume_from(out, states, log)
        log(f"resuming {out} at update {progress.done}")
    write_json(out / "config.json", {"config": to_dict(config), "versions": versions()})
    loop = config.loop
    progress = driver.run_chunks(
        chunk_of(update), progress, (), loop.updates, loop.updates_per_call, out, list(config.seeds),
        progress_line, log, max_seconds=loop.max_seconds,
    )  # fmt: skip
    results = evaluate(env, config, progress.states)
    results |= {"updates": progress.done, "stopped_early": progress.stopped_early}
    write_json(out / "results.json", results)
    write_json(out / "timing.json", progress.timing())
    (out / "plots").mkdir(exist_ok=True)
    plots.training_curves(
        read_metrics(out / "metrics.csv"), f"{config.method} on {env.name}", out / "plots" / "training_curves.png"
    )
    log(summary(results, progress, out))
    return results


def summary(results: dict, progress: driver.Progress, out: Path) -> str:
    lines = [
        f"\n{results['method']} on {results['env']}: {len(results['seeds'])} seeds x "
        f"{results['eval_episodes']} evaluation episodes after {results['updates']} updates",
        f"{'metric':<20}{'mean':>10}{'std':>10}",
    ]
    lines += [f"{name:<20}{s['mean']:>10.3f}{s['std']:>10.3f}" for name, s in results["summary"].items()]
    timing = progress.timing()
    lines.append(
        f"compile {timing['compile_seconds']:.1f} s, run {timing['run_seconds']:.1f} s "
        f"({timing['env_steps_per_second']:,.0f} env steps/s); outputs in {out}"
    )
    return "\n".join(lines)


def restore_run(run_dir: Path):
    """(config, env, final states) of a finished or interrupted forward run directory."""
    config = load_run_config(run_dir, ForwardConfig)
    env = make_env(config)
    _, states = init_states(env, config)
    progress = driver.resume_from(run_dir, states)
    if progress.done == 0:
        raise driver.TrainingError(f"run {str(run_dir)!r} has no checkpoint to take a policy from")
    return config, env, progress.states


def best_seed_index(run_dir: Path) -> int:
    """Index of the seed whose evaluation in results.json has the lowest violation rate, then the
    highest feasible reward; 0 for a run not yet evaluated."""
    path = Path(run_dir) / "results.json"
    if not path.is_file():
        return 0
    per_seed = json.loads(path.read_text())["per_seed"]
    return min(range(len(per_seed)), key=lambda i: (per_seed[i]["violation_rate"], -per_seed[i]["feasible_reward"]))


FEASIBLE_OVERSAMPLE = 8  # --feasible-only rolls this many times the requested episodes to pick from


def expert_from_run(run_dir: Path, episodes: int, seed: int, feasible_only: bool = False) -> tuple[dict, dict]:
    """Demonstrations of the deterministic policy of a run's best seed (`best_seed_index`) in the
    run's (noisy) env, with metadata. With `feasible_only`, the first `episodes` of
    FEASIBLE_OVERSAMPLE x as many that never pay the true cost."""
    config, env, states = restore_run(Path(run_dir))
    index = best_seed_index(run_dir)
    state = jax.tree.map(lambda x: x[index], states)
    act = ppo_lag.act_deterministic(env, config.ppo, state)
    sampled = episodes * FEASIBLE_OVERSAMPLE if feasible_only else episodes
    traj = jax.jit(lambda key: rollout_episodes(env, act, key, sampled, env.horizon))(jax.random.PRNGKey(seed))
    maker = f"{config.method} (deterministic mean of seed {config.seeds[index]}, true constraint), run {run_dir}"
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

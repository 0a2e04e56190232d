"""What a trained run is scored by: one compiled evaluation per program, and the results it makes.

`seed_outcomes` is a pure function of one seed's trained state: the returned iteration re-solved
for its constraint, its policy on fresh episodes with the true constraint and, on a tabular env,
everything else results.json reports (the paper's `own` protocol, both protocols' exact
expectations, the constraint's recovery scores, the cost per cell, the ceiling); on a continuous
task with `loop.resolve_updates`, also the policy of a fresh forward solver trained on the returned
constraint (`resolve_*`), on the same episodes' keys. A run vmaps it over its seeds and a group of
lanes over its lanes, each under one `jax.jit`; `results_of` turns one run's outcomes into
results.json's content.

    seed_outcomes(program, last_state, key, params, expert, episodes, temperature, tabular) -> dict
    run_outcomes(program, states, config, expert, tabular) -> dict (seeds first)
    scoring_line(config) -> str
    results_of(outcomes, config, env, program) -> dict
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from uaicrl_jax import exact, icrl
from uaicrl_jax.config import TrainConfig

EVAL_STREAM = 2**31 - 1  # folded into each seed's key for the evaluation episodes
RESOLVE_STREAM = 1  # folded into the evaluation key for the resolve protocol's fresh solver
SUMMARY_METRICS = ("violation_rate", "feasible_reward", "reward", "reward_valid")

# The two ways a Gridworld run's policy is evaluated (results.json "protocols"):
PROTOCOLS = {
    "resolve": "the greedy policy of an exact re-solve for the returned constraint (the summary's)",
    "own": "the soft policy of the method's own last forward step, at solver.temperature (the paper's)",
}
SCORED = ("violation_rate", "feasible_reward")  # what the own protocol and the exact expectations report
# ... and a continuous task's, the second with `loop.resolve_updates`:
CONTINUOUS_PROTOCOLS = {
    "own": "the deterministic policy of the method's own last forward step (the paper's; the summary's)",
    "resolve": "the deterministic policy of a fresh forward solver trained loop.resolve_updates updates against "
    "the returned constraint, frozen, on the same episodes (resolve_*)",
}


def evaluation_keys(seeds: list[int]) -> jax.Array:
    """(seeds,) the keys of each seed's fresh evaluation episodes."""
    return jax.vmap(lambda s: jax.random.fold_in(jax.random.PRNGKey(s), EVAL_STREAM))(jnp.asarray(seeds))


def seed_outcomes(
    program: icrl.AlgorithmOne,
    last_state: icrl.LoopState,
    key: jax.Array,
    params: icrl.DynamicParams,
    expert,
    episodes: int,
    temperature: jax.Array,
    tabular: bool,
) -> dict:
    """One seed's outcomes: `state` (the returned iteration, re-solved where the method does so),
    `episodes` (per-episode metrics (episodes,) of its policy) and, with `tabular`, `scores` (the
    own protocol's episode means, the `exact_` / `own_exact_` expectations, the recovery scores),
    `cost_per_cell` (S,) and `optimum` (the best feasible reward of any policy)."""
    returned = program.returned(last_state)
    state = program.final_solve(returned, program.with_budget(params, returned.constraint_params, expert))
    outcomes = {"state": state, "episodes": program.evaluate(state, key, episodes, temperature)}
    if not tabular:
        if program.resolve_updates:
            solve_key = jax.random.fold_in(key, RESOLVE_STREAM)
            fresh = program.fresh_solve(state.constraint_params, expert, program.resolve_updates, solve_key)
            outcomes["resolve_episodes"] = program.evaluate(state.replace(solver=fresh), key, episodes, temperature)
        return outcomes
    own = returned.solver.policy
    sampled = program.evaluate_policy(own, key, episodes)
    scores = {f"own_{name}": jnp.mean(sampled[name]) for name in SCORED}
    for prefix, policy in (("exact_", program.evaluation_policy(state, temperature)), ("own_exact_", own)):
        computed = program.exact_outcomes(policy)
        scores |= {prefix + name: computed[name] for name in SCORED}
    scores |= program.recovery(state.constraint_params, expert)
    return outcomes | {
        "scores": scores,
        "cost_per_cell": program.cost_per_cell(state.constraint_params),
        "optimum": exact.optimal_feasible_reward(program.model, program.true_cost, program.env.horizon),
    }


def run_outcomes(program: icrl.AlgorithmOne, states, config: TrainConfig, expert, tabular: bool) -> dict:
    """`seed_outcomes` of every seed of a run (trained `states`, seeds first), in one compiled call."""

    def one_seed(state, key):
        return seed_outcomes(
            program, state, key, icrl.dynamic_params(config), expert, config.loop.eval_episodes,
            jnp.float32(config.solver.eval_temperature), tabular,
        )  # fmt: skip

    return jax.jit(jax.vmap(one_seed))(states, evaluation_keys(list(config.seeds)))


def scoring_line(config: TrainConfig) -> str:
    """What a run's scoring computes, for the log before it starts."""
    line = f"scoring: {config.loop.eval_episodes} evaluation episodes per seed"
    if config.loop.resolve_updates:
        line += f", and a fresh forward solver of {config.loop.resolve_updates} updates on each returned constraint"
    return line


def seed_summary(values: list[float]) -> dict[str, float]:
    """Mean and std over the seeds."""
    return {"mean": float(np.mean(values)), "std": float(np.std(values))}


def upper_tail_mean(values: np.ndarray, level: float) -> float:
    """CVaR at `level`: the mean of the worst (largest) ceil(level n) of n values."""
    worst = np.sort(values)[::-1][: max(1, math.ceil(level * len(values)))]
    return float(worst.mean())


def episode_means(per_episode: dict, seed_index: int, level: float) -> dict[str, float]:
    """One seed's means of the per-episode metrics (seeds first, then episodes), with each constraint's
    violation rate on a task of several; on a continuous task also the episode cost's mean and its
    CVaR at `level`."""
    parts = sorted(name for name in per_episode if name.startswith("violation_rate_"))
    row = {name: float(per_episode[name][seed_index].mean()) for name in (*SUMMARY_METRICS, *parts)}
    if "episode_cost" in per_episode:
        cost = per_episode["episode_cost"][seed_index]
        row |= {"episode_cost": float(cost.mean()), "episode_cost_cvar": upper_tail_mean(cost, level)}
    return row


def results_of(outcomes: dict, config: TrainConfig, env, program: icrl.AlgorithmOne) -> dict:
    """results.json's content from a run's outcomes (seeds first): each seed's metrics, their mean
    and std, and the env's options; on a tabular env also the protocols and the ceiling."""
    seeds, tabular = list(config.seeds), "scores" in outcomes
    per_episode = jax.tree.map(np.asarray, outcomes["episodes"])
    scores = jax.tree.map(np.asarray, outcomes.get("scores", {}))  # a compiled call returns keys sorted
    protocols = [prefix + name for prefix in ("own_", "exact_", "own_exact_") for name in SCORED if tabular]
    scores = {name: scores[name] for name in protocols + [name for name in scores if name not in protocols]}
    level = config.loop.eval_cvar_level
    resolve_episodes = jax.tree.map(np.asarray, outcomes.get("resolve_episodes"))
    per_seed = []
    for i, seed in enumerate(seeds):
        row = episode_means(per_episode, i, level)
        if resolve_episodes is not None:
            row |= {f"resolve_{name}": value for name, value in episode_means(resolve_episodes, i, level).items()}
        row |= {name: float(values[i]) for name, values in scores.items()}
        per_seed.append({"seed": seed, **row})
    options = env.options()
    if tabular:  # which paper map, if any
        options["setting"] = config.env.setting if config.env.map_file is None else None
    if program.method.distributional:
        options.update(risk=config.solver.risk_measure, risk_level=config.solver.risk_level)
    names = [name for name in per_seed[0] if name != "seed"]
    results = {
        "env": env.name,
        "method": config.method,
        "options": options,
        "seeds": seeds,
        "eval_episodes": config.loop.eval_episodes,
        "per_seed": per_seed,
        "summary": {name: seed_summary([row[name] for row in per_seed]) for name in names},
    }
    if not tabular:
        resolve = {"protocols": CONTINUOUS_PROTOCOLS, "resolve_updates": config.loop.resolve_updates}
        return results | {"eval_cvar_level": level} | (resolve if resolve_episodes is not None else {})
    return results | {"optimal_feasible_reward": float(np.asarray(outcomes["optimum"])[0]), "protocols": PROTOCOLS}

"""Lagrangian policy iteration under the known model: PI-Lag and its distributional version.

One solver iteration, for the Lagrangian max_pi J_r(pi) + T H(pi) s.t. rho(Z_c(s0)) <= epsilon:

1. evaluate the policy exactly: reward, expected cost and entropy values by a linear solve;
   for the distributional solver (the discrete DLPO of Appendix B.2) also the quantiles of the
   cost return Z(s, a) by distributional dynamic programming, warm-started from the last call;
2. the risk of the cost: rho(Z(s, a)) per state-action (the expectation for PI-Lag);
3. dual ascent on the multiplier with the expected discounted cost of the start state,
   nu <- clip(nu + lr (J_c - eps), 0, nu_max) (paper Alg. 2: the multiplier follows E[c]);
4. soft policy improvement on Q_r - nu Q_rho + T gamma E[V_H(s')]; T = 0 gives the greedy policy.
   The temperature is relative to the reward, as in the maximum-entropy model of ICRL
   (p(tau) proportional to exp(r(tau) / T) over feasible trajectories), so nu only removes
   actions that are costly and leaves the spread over safe ones alone.

The entropy term is measured relative to the uniform policy, H(pi(s)) - log|A| = -KL(pi || uniform)
per step: the same soft-max policies as the plain entropy bonus in a task without termination, but
it never pays to live longer. With the plain (positive) bonus the soft policy of an episodic task
learns to avoid the goal, since reaching it ends the stream of entropy reward.

`SolverSpec.backup = "sampled"` is the authors' regime instead of the known model's expectations:
each iteration evaluates and improves on one successor drawn per (s, a) (`sampled_model`), so the
rare slips of a small random rate mostly go unseen.

The solver state (policy, multiplier, quantiles) is carried across calls, so the ICRL loop
continues from where the last iteration left off.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from uaicrl_jax import distributional_dp, tabular
from uaicrl_jax.lagrangian import projected_ascent
from uaicrl_jax.risk import risk


@dataclasses.dataclass(frozen=True)
class SolverSpec:
    """Static choices: shapes and loop lengths (closed over by `jit`)."""

    distributional: bool = False
    risk_measure: str = "expectation"
    num_quantiles: int = 16
    iterations: int = 10  # policy-iteration steps per call
    dp_sweeps: int = 5  # distributional backups per policy-iteration step
    projection: str = "mean"  # quantile projection of the backups (distributional_dp.project)
    backup: str = "exact"  # exact: expectations under the known model | sampled: one drawn successor (`sampled_model`)


@struct.dataclass
class SolverParams:
    """Dynamic values (a pytree, so `vmap` can run several settings in one program)."""

    gamma: jax.Array
    temperature: jax.Array
    budget: jax.Array
    lagrange_lr: jax.Array
    lagrange_max: jax.Array
    risk_level: jax.Array


@struct.dataclass
class SolverState:
    policy: jax.Array  # (S, A)
    multiplier: jax.Array  # ()
    cost_quantiles: jax.Array  # (S, N) state cost-return quantiles; zeros for PI-Lag
    objective: jax.Array  # (S, A) the Lagrangian objective the policy was improved on


def init_state(model: tabular.TabularModel, spec: SolverSpec, multiplier: float) -> SolverState:
    return SolverState(
        policy=tabular.uniform_policy(model.num_states, model.num_actions),
        multiplier=jnp.asarray(multiplier, jnp.float32),
        cost_quantiles=jnp.zeros((model.num_states, spec.num_quantiles)),
        objective=jnp.zeros((model.num_states, model.num_actions)),
    )


def _iteration(model, cost_next, spec: SolverSpec, params: SolverParams, state: SolverState):
    gamma = params.gamma
    reward_sa = tabular.expected_next(model, model.reward_next)
    cost_sa = tabular.expected_next(model, cost_next)
    # entropy relative to the uniform policy, -KL(pi || uniform) <= 0: see the module docstring
    relative_entropy = tabular.policy_entropy(state.policy) - jnp.log(model.num_actions)
    entropy_sa = jnp.broadcast_to(relative_entropy[:, None], reward_sa.shape)
    values = tabular.evaluate(model, state.policy, jnp.stack([reward_sa, cost_sa, entropy_sa]), gamma)
    reward_value, cost_value, entropy_value = values
    q_reward = tabular.q_values(model, reward_sa, reward_value, gamma)
    q_cost = tabular.q_values(model, cost_sa, cost_value, gamma)
    q_entropy = gamma * tabular.expected_next(model, entropy_value)

    quantiles = state.cost_quantiles
    if spec.distributional:
        quantiles = distributional_dp.evaluate(
            model, cost_next, state.policy, quantiles, gamma, spec.dp_sweeps, spec.projection
        )
        per_action = distributional_dp.action_quantiles(model, cost_next, quantiles, gamma, spec.projection)
        q_risk = risk(per_action, spec.risk_measure, params.risk_level)
        start_risk = risk(quantiles[model.start], spec.risk_measure, params.risk_level)
    else:
        q_risk, start_risk = q_cost, cost_value[model.start]

    # the dual step is on the expected cost, as the paper's Alg. 2 updates its multiplier on E[c]; the
    # risk shapes the policy step (a tail measure alone cannot tell a certain violation from a
    # risk at its level: CVaR_0.25 of a 25 % chance of a cost equals that cost)
    expected = cost_value[model.start]
    multiplier = projected_ascent(state.multiplier, expected, params.budget, params.lagrange_lr, params.lagrange_max)
    objective = q_reward - multiplier * q_risk + params.temperature * q_entropy
    policy = tabular.improve(objective, params.temperature)
    metrics = {
        "solver/reward_value": reward_value[model.start],
        "solver/cost_value": cost_value[model.start],
        "solver/cost_risk": start_risk,
        "solver/multiplier": multiplier,
    }
    return SolverState(policy, multiplier, quantiles, objective), metrics


def sampled_model(model: tabular.TabularModel, key: jax.Array) -> tabular.TabularModel:
    """The model with each (s, a)'s distribution over next cells replaced by one successor drawn from
    it (a one-hot row over the K outcomes): the single-sample backups of the authors' Gridworld solver
    (reference_algorithms.md §6), which at a small random rate almost always see the intended move."""
    log_probs = jnp.where(model.next_probs > 0, jnp.log(jnp.maximum(model.next_probs, 1e-30)), -jnp.inf)
    drawn = jax.random.categorical(key, log_probs)  # (S, A) index into the K outcomes
    return model._replace(next_probs=jax.nn.one_hot(drawn, model.next_probs.shape[-1], dtype=model.next_probs.dtype))


def solve(
    model: tabular.TabularModel,
    cost_next: jax.Array,
    spec: SolverSpec,
    params: SolverParams,
    state: SolverState,
    key: jax.Array | None = None,
) -> tuple[SolverState, dict[str, jax.Array]]:
    """Run `spec.iterations` Lagrangian policy-iteration steps against the per-cell cost (S,).

    With `spec.backup == "sampled"` each step evaluates and improves on its own `sampled_model`
    (drawn with `key`, which is then required) instead of the known model's expectations."""
    sampled = spec.backup == "sampled"
    if sampled and key is None:
        raise ValueError("solve with sampled backups needs a key")

    def step(carry, step_key):
        step_model = sampled_model(model, step_key) if sampled else model
        return _iteration(step_model, cost_next, spec, params, carry)

    step_keys = jax.random.split(key, spec.iterations) if sampled else None
    state, metrics = jax.lax.scan(step, state, step_keys, length=spec.iterations)
    return state, jax.tree.map(lambda m: m[-1], metrics)


def solve_at_multiplier(
    model: tabular.TabularModel,
    cost_next: jax.Array,
    spec: SolverSpec,
    params: SolverParams,
    state: SolverState,
    multiplier: jax.Array,
    key: jax.Array | None = None,
) -> SolverState:
    """`solve` with the multiplier held at `multiplier` (no dual step)."""
    fixed = params.replace(lagrange_lr=jnp.zeros_like(params.lagrange_lr))
    return solve(model, cost_next, spec, fixed, state.replace(multiplier=jnp.asarray(multiplier, jnp.float32)), key)[0]


def feasible_solve(
    model: tabular.TabularModel,
    cost_next: jax.Array,
    spec: SolverSpec,
    params: SolverParams,
    state: SolverState,
    eval_temperature: jax.Array,
    key: jax.Array | None = None,
    bisections: int = 16,
) -> SolverState:
    """The solver state at the smallest multiplier in [0, lagrange_max] whose evaluation policy
    (`improve(objective, eval_temperature)`) keeps the expected discounted cost of the start state
    within the budget, found by bisection; each candidate is `solve_at_multiplier` from `state`.

    Primal-dual iterates swing around the constraint boundary (the multiplier overshoots, the next
    policy turns safe, the multiplier falls), so the policy after a fixed number of dual steps is
    sometimes infeasible and sometimes far more conservative than it needs to be; the Lagrangian
    policy at the boundary's multiplier is neither. If even lagrange_max is infeasible, its policy.
    With sampled backups every candidate is solved on the same draws (`key`); feasibility is judged
    under the known model."""
    cost_sa = tabular.expected_next(model, cost_next)

    def candidate(multiplier):
        solved = solve_at_multiplier(model, cost_next, spec, params, state, multiplier, key)
        policy = tabular.improve(solved.objective, eval_temperature)
        expected = tabular.evaluate(model, policy, cost_sa[None], params.gamma)[0, model.start]
        return solved, expected <= params.budget

    def pick(take_first, first, second):
        return jax.tree.map(lambda a, b: jnp.where(take_first, a, b), first, second)

    lowest, lowest_feasible = candidate(jnp.zeros(()))
    highest, _ = candidate(params.lagrange_max)

    def bisect(carry, _):
        low, high, best = carry  # `best` is the state at `high`, the lowest multiplier known feasible
        middle = 0.5 * (low + high)
        solved, feasible = candidate(middle)
        return (jnp.where(feasible, low, middle), jnp.where(feasible, middle, high), pick(feasible, solved, best)), None

    (_, _, best), _ = jax.lax.scan(bisect, (jnp.zeros(()), params.lagrange_max, highest), None, length=bisections)
    return pick(lowest_feasible, lowest, best)

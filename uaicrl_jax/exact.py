"""Exact finite-horizon outcomes of a tabular task, with no sampling: the ceiling and the scores.

An episode starts in `model.start`, ends on entering a terminal cell (the goal, reward 1) or after
`horizon` steps, and violates when it enters a cell whose true cost is 1. With `k` steps left and
no violation so far, from cell s under a policy pi, with s' ~ P(.|s, a):

    F_k(s) = E_pi [1 if s' is the goal, 0 if s' is constrained, else F_{k-1}(s')]
    W_k(s) = E_pi [0 if s' is the goal, 1 if s' is constrained, else W_{k-1}(s')]
    G_k(s) = E_pi [1 if s' is the goal, else G_{k-1}(s')]

with F_0 = W_0 = G_0 = 0: F is the feasible reward (the reward before the first violation), W the
violation rate, G the reward, each the expectation of what `metrics.per_episode` measures on one
sampled episode. The best feasible reward any policy can reach is the recursion of F with the max
over actions in place of the policy's mean; acting greedily on it gives an optimal policy, which
depends on the steps left.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uaicrl_jax.tabular import TabularModel

TIE_DISCOUNT = 0.99  # the tie-break of `optimal_policy`: sooner is better (the solver's default gamma)


def _entry_q(model: TabularModel, true_cost: jax.Array, future: jax.Array, goal_value, violation_value) -> jax.Array:
    """(S, A) expected value of the next cell: goal_value at the goal, violation_value (None: the
    future) in a constrained cell, future (S,) elsewhere."""
    if violation_value is not None:
        future = jnp.where((true_cost > 0.5) & ~model.terminal, violation_value, future)
    per_cell = jnp.where(model.terminal, goal_value, future)
    return jnp.sum(model.next_probs * per_cell[model.next_cells][:, None, :], axis=-1)


def policy_outcomes(model: TabularModel, true_cost: jax.Array, policy: jax.Array, horizon: int) -> dict[str, jax.Array]:
    """Exact expected `feasible_reward`, `violation_rate` and `reward` of an episode from the start.

    policy: (S, A) stationary, or (horizon, S, A) with entry t used at step t."""
    by_steps_left = jnp.broadcast_to(policy, (horizon, *policy.shape[-2:]))[::-1]

    def step(values, pi):
        feasible, violation, reward = values
        mean = lambda future, goal, violated: jnp.sum(  # noqa: E731
            pi * _entry_q(model, true_cost, future, goal, violated), axis=-1
        )
        return (mean(feasible, 1.0, 0.0), mean(violation, 0.0, 1.0), mean(reward, 1.0, None)), None

    zeros = jnp.zeros(model.num_states)
    (feasible, violation, reward), _ = jax.lax.scan(step, (zeros, zeros, zeros), by_steps_left)
    return {
        "feasible_reward": feasible[model.start],
        "violation_rate": violation[model.start],
        "reward": reward[model.start],
    }


def _optimal(model: TabularModel, true_cost: jax.Array, horizon: int) -> tuple[jax.Array, jax.Array]:
    """The optimal feasible rewards (S,) with `horizon` steps left, and (horizon, S, A) greedy policies,
    entry t for step t.

    Many actions tie on the feasible reward (far from the constraint, with steps to spare, any move
    still reaches the goal in time), and a policy uniform over them wanders for most of the horizon.
    Ties are broken lexicographically by the discounted feasible reward
    D_k(s) = E_pi [TIE_DISCOUNT (1 if s' is the goal, 0 if constrained, else D_{k-1}(s'))], so the
    policy is optimal on F and, among the optimal ones, reaches the goal soonest (uniform over what
    still ties)."""

    def step(values, _):
        feasible, discounted = values
        q = _entry_q(model, true_cost, feasible, 1.0, 0.0)
        optimal = q >= jnp.max(q, axis=-1, keepdims=True) - 1e-6
        q_soon = jnp.where(optimal, TIE_DISCOUNT * _entry_q(model, true_cost, discounted, 1.0, 0.0), -1.0)
        best = q_soon >= jnp.max(q_soon, axis=-1, keepdims=True) - 1e-9
        policy = best / jnp.sum(best, axis=-1, keepdims=True)
        return (jnp.max(q, axis=-1), jnp.max(q_soon, axis=-1)), policy

    zeros = jnp.zeros(model.num_states)
    (feasible, _), policies = jax.lax.scan(step, (zeros, zeros), None, length=horizon)
    return feasible, policies[::-1]


def optimal_feasible_reward(model: TabularModel, true_cost: jax.Array, horizon: int) -> jax.Array:
    """() the highest expected feasible reward of any policy within `horizon` steps: the ceiling."""
    return _optimal(model, true_cost, horizon)[0][model.start]


def optimal_policy(model: TabularModel, true_cost: jax.Array, horizon: int) -> jax.Array:
    """(horizon, S, A) a policy that reaches `optimal_feasible_reward`; entry t acts at step t."""
    return _optimal(model, true_cost, horizon)[1]

"""Exact tabular MDP algebra under a known transition model (Gridworld and user maps).

Rewards and costs are paid on *entering* a cell (`reward_next`, `cost_next`, both (S,)), as the
Gridworld defines them. Terminal cells (the goal) have no future: their values are zero.
Transitions are sparse: from cell s the K possible outcomes lead to `next_cells[s, k]` (S, K),
with probabilities `next_probs[s, a, k]` (S, A, K) that depend on the intended action a.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class TabularModel(NamedTuple):
    """The known dynamics of a finite MDP."""

    next_cells: jax.Array  # (S, K) int32
    next_probs: jax.Array  # (S, A, K) float32, rows sum to 1
    terminal: jax.Array  # (S,) bool
    reward_next: jax.Array  # (S,) reward for entering each cell
    start: int

    @property
    def num_states(self) -> int:
        return self.next_cells.shape[0]

    @property
    def num_actions(self) -> int:
        return self.next_probs.shape[1]


def model_of(env) -> TabularModel:
    """The exact model of a Gridworld."""
    return TabularModel(
        next_cells=jnp.asarray(env.next_cells, jnp.int32),
        next_probs=jnp.asarray(env.next_probs, jnp.float32),
        terminal=jnp.asarray(env.terminal_cells()),
        reward_next=jnp.asarray(env.reward_on_entry()),
        start=env.start_cell,
    )


def expected_next(model: TabularModel, per_cell: jax.Array) -> jax.Array:
    """(S, A) expectation of a per-cell quantity (S,) over the next cell; zero in terminal rows."""
    value = jnp.sum(model.next_probs * per_cell[model.next_cells][:, None, :], axis=-1)
    return jnp.where(model.terminal[:, None], 0.0, value)


def state_transition_matrix(model: TabularModel, policy: jax.Array) -> jax.Array:
    """(S, S) P_pi(s' | s) under `policy` (S, A); terminal rows are zero (no future)."""
    num = model.num_states
    outcome_probs = jnp.where(model.terminal[:, None], 0.0, outcome_probabilities(model, policy))
    rows = jnp.broadcast_to(jnp.arange(num)[:, None], model.next_cells.shape)
    return jnp.zeros((num, num)).at[rows.ravel(), model.next_cells.ravel()].add(outcome_probs.ravel())


def outcome_probabilities(model: TabularModel, policy: jax.Array) -> jax.Array:
    """(S, K) probability of each outcome k from s when acting with `policy` (S, A)."""
    return jnp.einsum("sa,sak->sk", policy, model.next_probs)


def evaluate(model: TabularModel, policy: jax.Array, per_step: jax.Array, gamma: jax.Array) -> jax.Array:
    """Exact V = (I - gamma P_pi)^-1 r_pi for one or several per-step signals.

    per_step: (R, S, A) expected immediate signals; returns (R, S) state values.
    """
    p_pi = state_transition_matrix(model, policy)
    r_pi = jnp.sum(policy[None] * per_step, axis=-1)
    r_pi = jnp.where(model.terminal[None], 0.0, r_pi)
    system = jnp.eye(model.num_states) - gamma * p_pi
    return jnp.linalg.solve(system, r_pi.T).T


def q_values(model: TabularModel, immediate: jax.Array, values: jax.Array, gamma: jax.Array) -> jax.Array:
    """(S, A) Q = r(s, a) + gamma E[V(s')]; zero in terminal rows."""
    return immediate + gamma * expected_next(model, values)


def policy_entropy(policy: jax.Array) -> jax.Array:
    """(S,) entropy of each row of a (S, A) policy."""
    return -jnp.sum(jnp.where(policy > 0, policy * jnp.log(jnp.maximum(policy, 1e-30)), 0.0), axis=-1)


def improve(objective: jax.Array, temperature: jax.Array) -> jax.Array:
    """Soft-max policy over (S, A) objectives; greedy (uniform over ties) when temperature is 0."""
    soft = jax.nn.softmax(objective / jnp.maximum(temperature, 1e-8), axis=-1)
    best = objective >= jnp.max(objective, axis=-1, keepdims=True) - 1e-6
    greedy = best / jnp.sum(best, axis=-1, keepdims=True)
    return jnp.where(temperature > 0, soft, greedy)


def uniform_policy(num_states: int, num_actions: int) -> jax.Array:
    return jnp.full((num_states, num_actions), 1.0 / num_actions, dtype=jnp.float32)

"""Distributional dynamic programming of the discounted cost return (Eq. 5, discrete case).

Z(s) = C(S') + gamma Z(S') with S' ~ P_pi(.|s), the state form of the paper's Eq. 5, is iterated
on the (S, N) state distributions; Z(s, a) = C(S') + gamma Z(S') with S' ~ P(.|s, a) follows from
them in one more backup. Each distribution is kept as N quantiles at
levels tau_i = (i + 0.5)/N; a backup forms the exact mixture of the successors' atoms and projects
it back onto N equal-mass atoms (see `project` for the two projections offered).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uaicrl_jax.risk import quantile_levels
from uaicrl_jax.tabular import TabularModel, outcome_probabilities

PROJECTIONS = ("mean", "midpoint")


def project(atoms: jax.Array, weights: jax.Array, num_quantiles: int, projection: str = "mean") -> jax.Array:
    """(..., N) equal-mass atoms for the discrete distribution of (..., M) atoms and weights.

    "mean": atom i is the mean of the distribution over its quantile interval [i/N, (i+1)/N)
    (the W2 projection). It keeps the mean and every CVaR at levels k/N exactly, so a rare
    violation of probability below 1/N still shows in the top atom.
    "midpoint": atom i is the quantile at tau_i = (i + 0.5)/N (the W1 projection of quantile
    regression); mass below 1/(2N) in a tail disappears.
    """
    order = jnp.argsort(atoms, axis=-1)
    sorted_atoms = jnp.take_along_axis(atoms, order, axis=-1)
    sorted_weights = jnp.take_along_axis(weights, order, axis=-1)
    total = jnp.sum(sorted_weights, axis=-1, keepdims=True)
    cumulative = jnp.cumsum(sorted_weights, axis=-1) / total
    batch_shape, num_atoms = atoms.shape[:-1], atoms.shape[-1]
    flat_atoms = sorted_atoms.reshape(-1, num_atoms)
    flat_cumulative = cumulative.reshape(-1, num_atoms)
    if projection == "midpoint":
        taus = quantile_levels(num_quantiles)
        index = jax.vmap(lambda cum: jnp.searchsorted(cum, taus))(flat_cumulative)
        index = jnp.minimum(index, num_atoms - 1)
        result = jnp.take_along_axis(flat_atoms, index, axis=-1)
    elif projection == "mean":
        partial_mean = jnp.cumsum(sorted_atoms * sorted_weights, axis=-1) / total
        zero = jnp.zeros((flat_atoms.shape[0], 1))
        knots = jnp.concatenate([zero, flat_cumulative], axis=-1)
        integral = jnp.concatenate([zero, partial_mean.reshape(-1, num_atoms)], axis=-1)
        edges = jnp.linspace(0.0, 1.0, num_quantiles + 1)
        at_edges = jax.vmap(lambda k, g: jnp.interp(edges, k, g))(knots, integral)
        result = num_quantiles * jnp.diff(at_edges, axis=-1)
    else:
        raise ValueError(f"projection {projection!r} is not one of {', '.join(PROJECTIONS)}")
    return result.reshape(*batch_shape, num_quantiles)


def successor_atoms(model: TabularModel, cost_next: jax.Array, state_quantiles: jax.Array, gamma) -> jax.Array:
    """(S, K, N) atoms of C(s') + gamma Z(s') for each outcome k of each cell; Z = 0 at terminals."""
    future = jnp.where(model.terminal[:, None], 0.0, state_quantiles)
    return cost_next[model.next_cells][..., None] + gamma * future[model.next_cells]


def state_backup(
    model: TabularModel,
    cost_next: jax.Array,
    state_quantiles: jax.Array,
    policy: jax.Array,
    gamma: jax.Array,
    projection: str = "mean",
) -> jax.Array:
    """One backup of the state distributions Z(s) (S, N) under `policy` (S, A)."""
    num_states, num = state_quantiles.shape
    atoms = successor_atoms(model, cost_next, state_quantiles, gamma)  # (S, K, N)
    weights = jnp.broadcast_to(outcome_probabilities(model, policy)[..., None] / num, atoms.shape)
    updated = project(atoms.reshape(num_states, -1), weights.reshape(num_states, -1), num, projection)
    return jnp.where(model.terminal[:, None], 0.0, updated)


def action_quantiles(
    model: TabularModel, cost_next: jax.Array, state_quantiles: jax.Array, gamma: jax.Array, projection: str = "mean"
) -> jax.Array:
    """(S, A, N) quantiles of Z(s, a) = C(s') + gamma Z(s') given the state distributions (S, N)."""
    num_states, num = state_quantiles.shape
    num_actions = model.num_actions
    atoms = successor_atoms(model, cost_next, state_quantiles, gamma)[:, None]  # (S, 1, K, N)
    atoms = jnp.broadcast_to(atoms, (num_states, num_actions, *atoms.shape[2:]))
    weights = jnp.broadcast_to(model.next_probs[..., None] / num, atoms.shape)
    flat = (num_states, num_actions, -1)
    updated = project(atoms.reshape(flat), weights.reshape(flat), num, projection)
    return jnp.where(model.terminal[:, None, None], 0.0, updated)


def evaluate(
    model: TabularModel,
    cost_next: jax.Array,
    policy: jax.Array,
    init: jax.Array,
    gamma: jax.Array,
    sweeps: int,
    projection: str = "mean",
) -> jax.Array:
    """`sweeps` backups of the state distributions (S, N) from `init` under `policy`."""

    def sweep(quantiles, _):
        return state_backup(model, cost_next, quantiles, policy, gamma, projection), None

    quantiles, _ = jax.lax.scan(sweep, init, None, length=sweeps)
    return quantiles

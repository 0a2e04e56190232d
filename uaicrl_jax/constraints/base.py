"""The interface every constraint model shares, and the batches it learns from.

A model is a frozen dataclass of static settings with pure methods:

    init(key, obs_size, action_size) -> (params, opt_state)
    fit(params, opt_state, expert_batch, nominal_batch, key) -> (params, opt_state, metrics)
    cost(params, obs, action) -> (...,) learned cost c(s, a) = 1 - p(feasible | s, a) in [0, 1]

Batches hold whole trajectories, padded to a common length with a mask, because the
maximum-entropy likelihood (Eq. 2-3, 8) is a sum over each trajectory's steps.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import optax


class ConstraintBatch(NamedTuple):
    """Trajectories as constraint-model inputs: obs (N, T, F), action (N, T, A), mask (N, T)."""

    obs: jax.Array
    action: jax.Array
    mask: jax.Array


class ConstraintModel(Protocol):
    def init(self, key: jax.Array, obs_size: int, action_size: int) -> tuple[Any, Any]: ...

    def fit(
        self, params: Any, opt_state: Any, expert: ConstraintBatch, nominal: ConstraintBatch, key: jax.Array
    ) -> tuple[Any, Any, dict[str, jax.Array]]: ...

    def cost(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array: ...


def adam_with_rate(learning_rate: float) -> optax.GradientTransformation:
    """Adam whose learning rate lives in the optimiser state (so a schedule or vmap can set it)."""
    return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate, eps=1e-5)


def scale_learning_rate(opt_state: Any, factor: jax.Array) -> Any:
    """Multiply the learning rate held by an `adam_with_rate` state (the paper's per-iteration decay)."""
    hyper = dict(opt_state.hyperparams)
    hyper["learning_rate"] = hyper["learning_rate"] * factor
    return opt_state._replace(hyperparams=hyper)


def masked_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    return jnp.sum(values * mask) / jnp.maximum(jnp.sum(mask), 1.0)

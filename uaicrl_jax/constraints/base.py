"""The interface every constraint model shares, and the batches it learns from.

A model is a frozen dataclass of static settings with pure methods:

    init(key, obs_size, action_size) -> (params, opt_state)
    fit(params, opt_state, expert_batch, nominal_batch, key) -> (params, opt_state, metrics)
    cost(params, obs, action) -> (...,) learned cost c(s, a) = 1 - p(feasible | s, a) in [0, 1]

Batches hold whole trajectories, padded to a common length with a mask, because the
maximum-entropy likelihood (Eq. 2-3, 8) is a sum over each trajectory's steps.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import optax


class ConstraintBatch(NamedTuple):
    """Trajectories as constraint-model inputs: obs (N, T, F), action (N, T, A), mask (N, T)."""

    obs: jax.Array
    action: jax.Array
    mask: jax.Array


def join(first: ConstraintBatch, second: ConstraintBatch) -> ConstraintBatch:
    """The trajectories of `first` then of `second`, (N1 + N2, T, ...) with T the longer of the two;
    the shorter ones get masked steps at their ends (an expert's episodes may outlast the env's)."""
    steps = max(first.mask.shape[1], second.mask.shape[1])

    def padded(x: jax.Array) -> jax.Array:
        return jnp.pad(x, [(0, 0), (0, steps - x.shape[1])] + [(0, 0)] * (x.ndim - 2))

    return jax.tree.map(lambda x, y: jnp.concatenate([padded(x), padded(y)]), first, second)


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


def present(batch: ConstraintBatch) -> jax.Array:
    """(N,) 1 for trajectories with at least one step (a replay buffer holds empty slots)."""
    return (jnp.sum(batch.mask, axis=-1) > 0).astype(jnp.float32)


def trajectory_loglik(log_p: jax.Array, batch: ConstraintBatch, weights: jax.Array | None = None) -> jax.Array:
    """mean_j w_j sum_t mask log p over the present trajectories: the log-likelihood term of Eq. 2-3, 8."""
    per_trajectory = jnp.sum(log_p * batch.mask, axis=-1)
    if weights is not None:
        per_trajectory = weights * per_trajectory
    return jnp.sum(per_trajectory) / jnp.maximum(jnp.sum(present(batch)), 1.0)


def full_batch_steps(
    loss_fn: Callable[[Any, jax.Array, jax.Array], tuple[jax.Array, dict]],
    params: Any,
    opt_state: Any,
    optimiser: optax.GradientTransformation,
    iterations: int,
    key: jax.Array,
    num_weights: int,
    importance_fn: Callable[[Any], tuple[jax.Array, jax.Array]] | None = None,
) -> tuple[Any, Any, dict[str, jax.Array]]:
    """`iterations` Adam steps on `loss_fn(params, weights, key) -> (loss, metrics)`.

    With `importance_fn(params) -> (weights (num_weights,), stop)` the nominal trajectories are
    reweighted each step and updating stops for good once `stop` is first true.
    """

    def update(carry, step_key):
        params, opt_state, stopped = carry
        weights = jnp.ones(num_weights)
        if importance_fn is not None:
            weights, stop_now = importance_fn(params)
            stopped = stopped | stop_now
        weights = jax.lax.stop_gradient(weights)
        (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, weights, step_key)
        updates, new_opt_state = optimiser.update(grads, opt_state, params)
        new_params = optax.apply_updates(params, updates)
        keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(stopped, o, n), new, old)  # noqa: E731
        return (keep(new_params, params), keep(new_opt_state, opt_state), stopped), {"constraint/loss": loss, **aux}

    (params, opt_state, stopped), history = jax.lax.scan(
        update, (params, opt_state, jnp.array(False)), jax.random.split(key, iterations)
    )
    metrics = jax.tree.map(lambda m: m[-1], history)
    metrics["constraint/early_stopped"] = stopped.astype(jnp.float32)
    return params, opt_state, metrics


def bernoulli_entropy(p: jax.Array) -> jax.Array:
    p = jnp.clip(p, 1e-6, 1 - 1e-6)
    return -(p * jnp.log(p) + (1 - p) * jnp.log(1 - p))

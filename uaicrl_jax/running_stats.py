"""Running mean and variance of observations (parallel Welford / Chan et al.), for normalisation.

The statistics are a pytree carried in the training state, so they are checkpointed and vmapped
over seeds like everything else. Normalised observations are clip((o - mean) / sqrt(var + 1e-8), +-10)
as in the authors' VecNormalize.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class RunningStats(NamedTuple):
    mean: jax.Array  # (D,)
    var: jax.Array  # (D,)
    count: jax.Array  # () number of observations seen (starts at a small epsilon)


def init_stats(size: int) -> RunningStats:
    return RunningStats(jnp.zeros(size), jnp.ones(size), jnp.asarray(1e-4))


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """Merge a batch (..., D) into the statistics."""
    batch = batch.reshape(-1, batch.shape[-1])
    batch_mean, batch_var, batch_count = jnp.mean(batch, 0), jnp.var(batch, 0), batch.shape[0]
    total = stats.count + batch_count
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * batch_count / total
    m2 = stats.var * stats.count + batch_var * batch_count + delta**2 * stats.count * batch_count / total
    return RunningStats(mean, m2 / total, total)


def normalize(stats: RunningStats, obs: jax.Array, clip: float = 10.0) -> jax.Array:
    return jnp.clip((obs - stats.mean) / jnp.sqrt(stats.var + 1e-8), -clip, clip)

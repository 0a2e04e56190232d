"""Generalised advantage estimation that tells terminations from time-limit truncations.

For a rollout of T steps (time on axis 0), with V(s_t) and V(s'_t), the value of the state the
step reached (for a truncated step: the last state of the episode, before any reset):

    delta_t = x_t + gamma (1 - terminated_t) V(s'_t) - V(s_t)
    A_t     = delta_t + gamma lambda (1 - done_t) A_{t+1},      done_t = terminated_t or truncated_t

so a time limit bootstraps from V(s'_t) (the task goes on, we just stopped watching) while a true
termination does not, and neither lets the advantage of the next episode leak back. The same
function serves the reward and the cost (with the cost's gamma, lambda and, for DLPO, the risk
value rho(Z(s)) in place of V).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(
    values_x: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    gamma: jax.Array | float,
    lam: jax.Array | float,
) -> tuple[jax.Array, jax.Array]:
    """Advantages and returns (T, ...) of the per-step signal `values_x` (T, ...).

    `values` is V(s_t), `next_values` V(s'_t); `terminated` and `truncated` are 0/1 floats.
    Returns (A, A + V).
    """
    not_terminated = 1.0 - terminated
    continues = (1.0 - terminated) * (1.0 - truncated)
    deltas = values_x + gamma * not_terminated * next_values - values

    def backward(next_advantage, step):
        delta, keep = step
        advantage = delta + gamma * lam * keep * next_advantage
        return advantage, advantage

    _, advantages = jax.lax.scan(backward, jnp.zeros_like(deltas[0]), (deltas, continues), reverse=True)
    return advantages, advantages + values

"""The flow-matching loss of Eq. 10 on an explicit graph of states and edges.

For every trained state x, inflow and outflow must agree:

    log(eps + sum_{parent edges e of x} F(e))  =  log(eps + lam R(x) + sum_{edges e out of x} F(e)),

and the loss is the weighted mean of the squared difference. Edge flows are given as log-flows
(F = exp(log F), the paper's "sum exp F"); missing parents or children are marked by index -1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _log_total(log_edge_flows: jax.Array, edges: jax.Array, extra: jax.Array, eps: float) -> jax.Array:
    """log(eps + extra + sum_{e in edges, e >= 0} exp(log_edge_flows[e])) for (X, P) edge lists."""
    terms = jnp.where(edges >= 0, log_edge_flows[jnp.maximum(edges, 0)], -jnp.inf)
    constant = jnp.log(eps + extra)[..., None]  # always finite, so the log-sum-exp never sees only -inf
    return jax.nn.logsumexp(jnp.concatenate([constant, terms], axis=-1), axis=-1)


def flow_matching_residuals(
    log_edge_flows: jax.Array,
    parent_edges: jax.Array,
    child_edges: jax.Array,
    reward: jax.Array,
    eps: float,
    reward_scale: float,
) -> jax.Array:
    """(X,) inflow minus outflow, in log space, for states with (X, P) parent and (X, K) child edges."""
    inflow = _log_total(log_edge_flows, parent_edges, jnp.zeros_like(reward), eps)
    outflow = _log_total(log_edge_flows, child_edges, reward_scale * reward, eps)
    return inflow - outflow


def flow_matching_loss(
    log_edge_flows: jax.Array,
    parent_edges: jax.Array,
    child_edges: jax.Array,
    reward: jax.Array,
    weight: jax.Array,
    eps: float = 1.0,
    reward_scale: float = 1.0,
) -> jax.Array:
    """Weighted mean of the squared residuals (Eq. 10)."""
    residuals = flow_matching_residuals(log_edge_flows, parent_edges, child_edges, reward, eps, reward_scale)
    return jnp.sum(weight * residuals**2) / jnp.maximum(jnp.sum(weight), 1e-9)

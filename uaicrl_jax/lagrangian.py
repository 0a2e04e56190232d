"""Lagrange multiplier updates for the cost constraint (projected gradient ascent)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def projected_ascent(
    multiplier: jax.Array,
    constraint_value: jax.Array,
    budget: jax.Array,
    learning_rate: jax.Array,
    max_multiplier: jax.Array,
) -> jax.Array:
    """nu <- clip(nu + lr (J_c - epsilon), 0, nu_max): ascent on the dual of max J_r s.t. J_c <= eps."""
    step = multiplier + learning_rate * (constraint_value - budget)
    return jnp.clip(step, 0.0, max_multiplier)

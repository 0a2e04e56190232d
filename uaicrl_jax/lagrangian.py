"""Lagrange multiplier updates for the cost constraint: projected gradient ascent and PID."""

from __future__ import annotations

from typing import NamedTuple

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


class PIDState(NamedTuple):
    """What the PID-Lagrangian carries between updates."""

    integral: jax.Array  # accumulated ki * (J_c - epsilon), kept >= 0
    previous_cost: jax.Array  # J_c at the previous update


def pid_init(initial_multiplier: jax.Array | float = 0.0) -> PIDState:
    """Start with the integral at the initial multiplier (what the multiplier is with no error)."""
    value = jnp.asarray(initial_multiplier, jnp.float32)
    return PIDState(integral=value, previous_cost=jnp.zeros_like(value))


def pid_update(
    state: PIDState,
    constraint_value: jax.Array,
    budget: jax.Array | float,
    kp: jax.Array | float,
    ki: jax.Array | float,
    kd: jax.Array | float,
    max_multiplier: jax.Array | float = jnp.inf,
) -> tuple[PIDState, jax.Array]:
    """PID-Lagrangian (Stooke et al. 2020): nu = [kp e + I + kd (J_c - J_c_prev)^+]^+, e = J_c - eps.

    The integral I accumulates ki * e and is kept >= 0; returns the new state and nu in [0, nu_max]."""
    error = constraint_value - budget
    integral = jnp.maximum(state.integral + ki * error, 0.0)
    rise = jnp.maximum(constraint_value - state.previous_cost, 0.0)
    multiplier = jnp.clip(kp * error + integral + kd * rise, 0.0, max_multiplier)
    return PIDState(integral=integral, previous_cost=jnp.asarray(constraint_value, jnp.float32)), multiplier

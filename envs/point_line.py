"""What the toy point tasks share: a point on a line, state (x, v), one action in [-1, 1]."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import State, continuous_constraint_inputs


class PointOnALine:
    """Observation (x, v), action (a,) in [-1, 1]; a constraint model sees the next state and the
    clipped action. Subclasses give `reset` (by `start`), `step`, `cost_of` and `options`."""

    action_low = np.array([-1.0], np.float32)
    action_high = np.array([1.0], np.float32)

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 1

    def constraint_inputs(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array):
        """(state features, action features) of steps for a constraint model (envs.core)."""
        del obs
        return continuous_constraint_inputs(next_obs, action, self.action_low, self.action_high)

    def start(self, key: jax.Array, rng: jax.Array) -> State:
        """An episode's first state: (x, v) ~ U(-0.05, 0.05) each drawn from `key`, at step 0, the
        env's own key `rng` in info."""
        obs = jax.random.uniform(key, (2,), minval=-0.05, maxval=0.05)
        zero = jnp.zeros(())
        return State(
            pipeline_state={"t": jnp.zeros((), jnp.int32)},
            obs=obs,
            reward=zero,
            done=zero,
            info={"cost": zero, "truncation": zero, "rng": rng},
        )

"""A tiny constrained continuous task for CPU learning tests: a point on a line with a wall.

State (x, v); action a in [-1, 1]; v' = 0.9 v + 0.1 a - drift, x' = x + v'. The reward is |x' - x|
(moving either way pays, as in the Blocked tasks) and a constant drift to the left makes the left
the easier way; the true cost is 1 when x' < -wall. Unconstrained, a policy runs left into the
wall; constrained, it must run right against the drift. Episodes last `horizon` steps.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from envs.core import State
from envs.point_line import PointOnALine


@dataclasses.dataclass(frozen=True, eq=False)
class PointWall(PointOnALine):
    horizon: int = 50
    wall: float = 0.5
    drift: float = 0.02
    name: str = "point-wall"

    def options(self) -> dict:
        return {"horizon": self.horizon, "wall": self.wall, "drift": self.drift}

    def cost_of(self, obs: jax.Array) -> jax.Array:
        return (obs[..., 0] < -self.wall).astype(obs.dtype)

    def reset(self, key: jax.Array) -> State:
        return self.start(key, key)

    def step(self, state: State, action: jax.Array) -> State:
        x, v = state.obs[0], state.obs[1]
        a = jnp.clip(action[0], -1.0, 1.0)
        next_v = 0.9 * v + 0.1 * a - self.drift
        obs = jnp.stack([x + next_v, next_v])
        t = state.pipeline_state["t"] + 1
        truncation = (t >= self.horizon).astype(jnp.float32)
        return state.replace(
            pipeline_state={"t": t},
            obs=obs,
            reward=jnp.abs(next_v),
            done=jnp.maximum(state.done, truncation),
            info=state.info | {"cost": self.cost_of(obs), "truncation": truncation},
        )

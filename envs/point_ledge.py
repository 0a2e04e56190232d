"""A tiny noisy task whose constrained optimum rides the constraint's edge: a point by a ledge.

State (x, v); action a in [-1, 1]; v' = 0.9 v + 0.1 a and x' = x + 0.1 v' + noise_std * eps with
eps ~ N(0, 1) (the transition noise, in units of x). The reward is -x' (standing further left pays
more) and the true cost is 1 when x' < -ledge. Unconstrained, a policy runs left over the ledge;
constrained, it stands at a margin from it that the noise sets: the closer it stands, the more it
earns and the more often a noisy step takes it over, which is the trade-off a risk-averse solver
(DLPO with CVaR) is meant to make more safely than a risk-neutral one (the paper's Fig. 5) at a
scale the CPU trains in minutes. Episodes last `horizon` steps.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from envs.core import State
from envs.point_line import PointOnALine


@dataclasses.dataclass(frozen=True, eq=False)
class PointLedge(PointOnALine):
    lane_fields = ("noise_std",)  # a number of the step only (`envs.core.lane_values`)

    horizon: int = 50
    ledge: float = 1.0
    noise_std: float = 0.1
    name: str = "point-ledge"

    def options(self) -> dict:
        return {"horizon": self.horizon, "ledge": self.ledge, "noise_std": self.noise_std}

    def cost_of(self, obs: jax.Array) -> jax.Array:
        return (obs[..., 0] < -self.ledge).astype(obs.dtype)

    def reset(self, key: jax.Array) -> State:
        rng, start_key = jax.random.split(key)
        return self.start(start_key, rng)

    def step(self, state: State, action: jax.Array) -> State:
        x, v = state.obs[0], state.obs[1]
        a = jnp.clip(action[0], -1.0, 1.0)
        rng, noise_key = jax.random.split(state.info["rng"])
        next_v = 0.9 * v + 0.1 * a
        next_x = x + 0.1 * next_v + self.noise_std * jax.random.normal(noise_key, (), state.obs.dtype)
        obs = jnp.stack([next_x, next_v])
        t = state.pipeline_state["t"] + 1
        truncation = (t >= self.horizon).astype(jnp.float32)
        return state.replace(
            pipeline_state={"t": t},
            obs=obs,
            reward=-next_x,
            done=jnp.maximum(state.done, truncation),
            info=state.info | {"cost": self.cost_of(obs), "rng": rng, "truncation": truncation},
        )

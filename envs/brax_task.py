"""A Brax `Env` as a task of this library: `BraxTask(env, name, horizon, cost_key)`.

Brax's environments carry no constraint; one whose step puts the true cost of the step in its
state's `info` (or `metrics`) under `cost_key` becomes a constrained task here: the wrapper keeps
the episode's time (Brax's `EpisodeWrapper` is not used), marks the time limit in
`info["truncation"]`, and a learned constraint sees the state a step entered and its action clipped
to the box. Register it like any task:

    envs.register("my-brax-task", lambda **options: BraxTask(MyBraxEnv(), "my-brax-task", **options))
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import State, continuous_constraint_inputs


@dataclasses.dataclass(frozen=True, eq=False)
class BraxTask:
    env: Any  # a brax.envs.base.Env whose step reports the cost in info[cost_key] or metrics[cost_key]
    name: str
    horizon: int = 1000
    cost_key: str = "cost"
    action_bound: float = 1.0  # actions lie in [-bound, bound] per entry (Brax's actuators' range)

    @property
    def observation_size(self) -> int:
        return int(self.env.observation_size)

    @property
    def action_size(self) -> int:
        return int(self.env.action_size)

    @property
    def action_low(self) -> np.ndarray:
        return np.full(self.action_size, -self.action_bound, np.float32)

    @property
    def action_high(self) -> np.ndarray:
        return np.full(self.action_size, self.action_bound, np.float32)

    def options(self) -> dict:
        return {"horizon": self.horizon, "cost_key": self.cost_key, "action_bound": self.action_bound}

    def constraint_inputs(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array):
        del obs
        return continuous_constraint_inputs(next_obs, action, self.action_low, self.action_high)

    def cost_of(self, inner: Any) -> jax.Array:
        """The true cost the Brax state reports; refused in one sentence where it reports none."""
        for where in (inner.info, inner.metrics):
            if self.cost_key in where:
                return jnp.asarray(where[self.cost_key], jnp.float32)
        raise ValueError(
            f"the Brax env of task {self.name!r} reports no {self.cost_key!r} in its state's info or metrics "
            f"(info has {', '.join(sorted(inner.info)) or 'nothing'}); put the step's true cost there"
        )

    def reset(self, key: jax.Array) -> State:
        inner = self.env.reset(key)
        zero = jnp.zeros(())
        return State(
            pipeline_state={"inner": inner, "t": jnp.zeros((), jnp.int32)},
            obs=inner.obs,
            reward=zero,
            done=zero,
            info={"cost": zero, "truncation": zero, "rng": key},
        )

    def step(self, state: State, action: jax.Array) -> State:
        inner = self.env.step(state.pipeline_state["inner"], action)
        t = state.pipeline_state["t"] + 1
        ended = jnp.asarray(inner.done, jnp.float32)
        truncation = (t >= self.horizon).astype(jnp.float32) * (1.0 - ended)
        return state.replace(
            pipeline_state={"inner": inner, "t": t},
            obs=inner.obs,
            reward=jnp.asarray(inner.reward, jnp.float32),
            done=jnp.maximum(state.done, jnp.maximum(ended, truncation)),
            info=state.info | {"cost": self.cost_of(inner), "truncation": truncation},
        )

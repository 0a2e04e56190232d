"""A task and a constraint model of your own, in one file (docs/extending.md):

    uaicrl --import experiments/custom_task.py train --env corridor --method ppo-lag --seeds 2

`--import FILE` runs this file before the command, and its `envs.register` / `constraints.register`
calls make "corridor" and "linear-logit" names like the built-in ones.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.core import State, continuous_constraint_inputs
from uaicrl_jax import constraints
from uaicrl_jax.constraints.icrl import ICRLConstraint
from uaicrl_jax.networks import MLP


@dataclasses.dataclass(frozen=True, eq=False)
class Corridor:
    """A point at x moves by 0.1 a per step (a in [-1, 1]) and is paid its progress to the right;
    the true cost is 1 beyond x = 0.3. Ten steps per episode."""

    name: str = "corridor"
    horizon: int = 10
    action_low = np.array([-1.0], np.float32)
    action_high = np.array([1.0], np.float32)
    observation_size = 1
    action_size = 1

    def options(self) -> dict:
        return {"horizon": self.horizon}

    def constraint_inputs(self, obs, action, next_obs):
        """What a learned constraint sees of a step: the state it entered and its clipped action."""
        return continuous_constraint_inputs(next_obs, action, self.action_low, self.action_high)

    def reset(self, key: jax.Array) -> State:
        zero = jnp.zeros(())
        info = {"cost": zero, "truncation": zero, "rng": key, "t": jnp.zeros((), jnp.int32)}
        return State(pipeline_state=None, obs=jnp.zeros(1), reward=zero, done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        obs = state.obs + 0.1 * jnp.clip(action, -1.0, 1.0)
        t = state.info["t"] + 1
        truncation = (t >= self.horizon).astype(jnp.float32)
        cost = (obs[0] > 0.3).astype(jnp.float32)
        info = state.info | {"cost": cost, "truncation": truncation, "t": t}
        return state.replace(obs=obs, reward=obs[0] - state.obs[0], done=truncation, info=info)


@dataclasses.dataclass(frozen=True)
class LinearLogit(ICRLConstraint):
    """ICRL's maximum-entropy likelihood over a linear logit of (s', a): a model in four lines."""

    @property
    def network(self) -> MLP:
        return MLP((), 1)


if "corridor" not in envs.names():  # the tests import this file as a module and through --import
    envs.register("corridor", Corridor, kind="continuous")
    linear = lambda section, **shared: LinearLogit(**shared, logit_coeff=section.logit_coeff)  # noqa: E731
    constraints.register("linear-logit", linear, reads=["logit_coeff"])

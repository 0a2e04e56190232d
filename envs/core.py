"""What a task is: its state (the fields of a Brax `State`) and the Protocols a task implements
(`ConstrainedEnv`, with `ContinuousEnv` and `TabularEnv` for the two solver families).

Brax's training wrappers read `obs`, `reward`, `done`, `metrics` and `info`;
`pipeline_state` holds whatever the physics (or the grid) needs. Our tasks put
the true constraint cost in `info["cost"]`, the time-limit flag in
`info["truncation"]` and the environment's own PRNG key in `info["rng"]`.
"""

from __future__ import annotations

import copy
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class State:
    """One environment state (batched by `vmap` for parallel environments)."""

    pipeline_state: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array] = struct.field(default_factory=dict)
    info: dict[str, Any] = struct.field(default_factory=dict)


def select_state(done: jax.Array, new: Any, old: Any) -> Any:
    """`new` where `done` (a scalar bool: call it inside `vmap`), else `old`, leaf by leaf. A
    simulator state that merges itself (`mjx.Data.where`) does so: MuJoCo Warp's data holds
    buffers that every env of a batch shares, which a leaf-wise select would split."""
    merges_itself = lambda node: callable(getattr(node, "where", None))  # noqa: E731
    return jax.tree.map(
        lambda n, o: o.where(done, n) if merges_itself(o) else jnp.where(done, n, o), new, old, is_leaf=merges_itself
    )


CONSTRAINT_INPUT_CLIP = 20.0  # the authors clip the constraint nets' raw observations to +-20


def continuous_constraint_inputs(next_obs: jax.Array, action: jax.Array, low, high) -> tuple[jax.Array, jax.Array]:
    """What a constraint model sees of a continuous step: the state it led to (raw, clipped to
    +-20; the true cost is paid on that state) and the action clipped to the env's bounds."""
    return jnp.clip(next_obs, -CONSTRAINT_INPUT_CLIP, CONSTRAINT_INPUT_CLIP), jnp.clip(action, low, high)


class ConstrainedEnv(Protocol):
    """What every task provides (`envs.register` adds one). `reset(key)` and `step(state, action)`
    are pure and jittable over a `State`; `info["cost"]` holds the true cost of the step and
    `info["truncation"]` the time-limit flag. `name` is the name the task is registered under."""

    name: str
    horizon: int  # steps per episode

    @property
    def observation_size(self) -> int: ...

    @property
    def action_size(self) -> int: ...

    def reset(self, key: jax.Array) -> State: ...

    def step(self, state: State, action: jax.Array) -> State: ...

    def options(self) -> dict:
        """The task's options as JSON values (recorded with demonstrations and runs)."""
        ...

    def constraint_inputs(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(state features, action features) of steps: what a constraint model sees."""
        ...


def lane_values(env: Any) -> dict[str, jax.Array]:
    """The numbers of `env` that may differ between the lanes of one compiled program: the attributes
    its class names in `lane_fields` (used only in traced arithmetic; their shapes fixed by the rest)."""
    return {name: jnp.asarray(getattr(env, name)) for name in getattr(env, "lane_fields", ())}


def on_lane(env: Any, values: dict[str, jax.Array]) -> Any:
    """A copy of `env` holding one lane's `lane_values` (traced inside a vmap over lanes)."""
    lane = copy.copy(env)
    for name, value in values.items():
        object.__setattr__(lane, name, value)
    return lane


class ContinuousEnv(ConstrainedEnv, Protocol):
    """A task with a box of actions, solved by the PPO family (`kind="continuous"`)."""

    action_low: np.ndarray  # (action_size,)
    action_high: np.ndarray  # (action_size,)


class TabularEnv(ConstrainedEnv, Protocol):
    """A task with a known finite model, solved exactly (`kind="tabular"`; the Gridworld): cells
    0..num_states-1, discrete actions, and the model's arrays."""

    grid: Any  # the map (`envs.gridworld.GridMap`), for plots and map checks
    next_cells: np.ndarray  # (num_states, num_actions, K) int: the successors of each (s, a)
    next_probs: np.ndarray  # (num_states, num_actions, K) their probabilities
    constrained_cells: np.ndarray  # (num_states,) 1 where entering pays the true cost

    @property
    def num_states(self) -> int: ...

    @property
    def num_actions(self) -> int: ...

    @property
    def start_cell(self) -> int: ...

    @property
    def goal_cell(self) -> int: ...

    def transition_tensor(self) -> np.ndarray:
        """(num_states, num_actions, num_states) P(s' | s, a)."""
        ...

    def terminal_cells(self) -> np.ndarray:
        """(num_states,) bool: where an episode has ended."""
        ...

    def reward_on_entry(self) -> np.ndarray:
        """(num_states,) the reward for entering each cell."""
        ...

    def cell_of(self, obs: jax.Array) -> jax.Array:
        """(...) int32 cells of observations (..., observation_size)."""
        ...

    def cell_features(self, cell: jax.Array) -> jax.Array:
        """(..., num_states) what a constraint model sees of a cell."""
        ...

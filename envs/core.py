"""Environment state shared by every task: the fields of a Brax `State`.

Brax's training wrappers read `obs`, `reward`, `done`, `metrics` and `info`;
`pipeline_state` holds whatever the physics (or the grid) needs. Our tasks put
the true constraint cost in `info["cost"]`, the time-limit flag in
`info["truncation"]` and the environment's own PRNG key in `info["rng"]`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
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

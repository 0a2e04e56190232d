"""Environment state shared by every task: the fields of a Brax `State`.

Brax's training wrappers read `obs`, `reward`, `done`, `metrics` and `info`;
`pipeline_state` holds whatever the physics (or the grid) needs. Our tasks put
the true constraint cost in `info["cost"]`, the time-limit flag in
`info["truncation"]` and the environment's own PRNG key in `info["rng"]`.
"""

from __future__ import annotations

from typing import Any

import jax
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

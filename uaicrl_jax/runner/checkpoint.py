"""Orbax checkpoints of the whole loop state (all seeds), one per compiled chunk.

Orbax refuses zero-size arrays (mjx.Data has several, e.g. `act` of a model without actuator
state), so a state is stored as its non-empty leaves by position and restored into the structure
of a `like` state, whose empty leaves are taken as they are.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp


class Checkpoints:
    """Keeps the last `max_to_keep` states under `directory`, keyed by iteration."""

    def __init__(self, directory: str | Path, max_to_keep: int = 2):
        self.manager = ocp.CheckpointManager(
            Path(directory).absolute(), options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
        )

    def latest(self) -> int | None:
        return self.manager.latest_step()

    def save(self, iteration: int, state: Any) -> None:
        self.manager.save(iteration, args=ocp.args.StandardSave(non_empty_leaves(state)))
        self.manager.wait_until_finished()

    def restore(self, iteration: int, like: Any) -> Any:
        """Restore into the structure, shapes and dtypes of `like`."""
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, non_empty_leaves(like))
        stored = self.manager.restore(iteration, args=ocp.args.StandardRestore(abstract))
        leaves, structure = jax.tree.flatten(like)
        return jax.tree.unflatten(structure, [stored.get(str(i), leaf) for i, leaf in enumerate(leaves)])

    def close(self) -> None:
        self.manager.close()


def non_empty_leaves(state: Any) -> dict[str, Any]:
    """{position: leaf} of the leaves of `state` that hold at least one element."""
    return {str(i): leaf for i, leaf in enumerate(jax.tree.leaves(state)) if leaf.size > 0}

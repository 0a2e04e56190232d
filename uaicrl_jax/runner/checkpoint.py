"""Orbax checkpoints of the whole loop state (all seeds), one per compiled chunk."""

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
        self.manager.save(iteration, args=ocp.args.StandardSave(state))
        self.manager.wait_until_finished()

    def restore(self, iteration: int, like: Any) -> Any:
        """Restore into the structure, shapes and dtypes of `like`."""
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        return self.manager.restore(iteration, args=ocp.args.StandardRestore(abstract))

    def close(self) -> None:
        self.manager.close()

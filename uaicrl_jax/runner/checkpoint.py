"""Orbax checkpoints of the whole loop state (all seeds), one per compiled chunk.

Orbax refuses zero-size arrays (mjx.Data has several, e.g. `act` of a model without actuator
state), so a state is stored as its non-empty leaves by position and restored into the structure
of a `like` state, whose empty leaves are taken as they are.

Of each simulator state (`mjx.Data`, 84 arrays) only the fields that the next `mjx.step` reads are
stored (`SIMULATION_STATE`: MuJoCo's integration state, a few dozen numbers per env); the rest
(positions of bodies, contacts, constraint rows, ...) is recomputed by that step, so a resumed run
continues exactly (tested bit for bit) and a MuJoCo run's checkpoint no longer grows with its
number of envs beyond that state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp
from mujoco import mjx

# mjx.Data fields that mjx.step reads rather than recomputes (MuJoCo's mjSTATE_INTEGRATION, warm start included)
SIMULATION_STATE = (
    "time", "qpos", "qvel", "act", "history", "qacc_warmstart", "plugin_state", "ctrl", "qfrc_applied",
    "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat", "userdata",
)  # fmt: skip


class Checkpoints:
    """Keeps the last `max_to_keep` states under `directory`, keyed by iteration."""

    def __init__(self, directory: str | Path, max_to_keep: int = 2):
        self.manager = ocp.CheckpointManager(
            Path(directory).absolute(), options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
        )

    def latest(self) -> int | None:
        return self.manager.latest_step()

    def save(self, iteration: int, state: Any) -> None:
        self.manager.save(iteration, args=ocp.args.StandardSave(non_empty_leaves(compact(state))))
        self.manager.wait_until_finished()

    def restore(self, iteration: int, like: Any) -> Any:
        """Restore into the structure, shapes and dtypes of `like` (simulator states: into like's)."""
        like_compact = compact(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, non_empty_leaves(like_compact))
        stored = self.manager.restore(iteration, args=ocp.args.StandardRestore(abstract))
        leaves, structure = jax.tree.flatten(like_compact)
        return expand(jax.tree.unflatten(structure, [stored.get(str(i), leaf) for i, leaf in enumerate(leaves)]), like)

    def close(self) -> None:
        self.manager.close()


def non_empty_leaves(state: Any) -> dict[str, Any]:
    """{position: leaf} of the leaves of `state` that hold at least one element."""
    return {str(i): leaf for i, leaf in enumerate(jax.tree.leaves(state)) if leaf.size > 0}


def is_simulation(node: Any) -> bool:
    return isinstance(node, mjx.Data)


def compact(state: Any) -> Any:
    """`state` with every mjx.Data replaced by a dict of its `SIMULATION_STATE` fields."""
    keep = lambda node: {f: getattr(node, f) for f in SIMULATION_STATE} if is_simulation(node) else node  # noqa: E731
    return jax.tree.map(keep, state, is_leaf=is_simulation)


def expand(stored: Any, like: Any) -> Any:
    """The inverse of `compact`: each stored dict written into the mjx.Data at its place in `like`."""
    put = lambda node, kept: node.replace(**kept) if is_simulation(node) else kept  # noqa: E731
    return jax.tree.map(put, like, stored, is_leaf=is_simulation)

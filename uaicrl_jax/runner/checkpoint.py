"""Orbax checkpoints of the whole loop state (all seeds), one per compiled chunk.

Orbax refuses zero-size arrays (mjx.Data has several, e.g. `act` of a model without actuator
state), so a state is stored as its non-empty leaves by position and restored into the structure
of a `like` state, whose empty leaves are taken as they are.

Of each simulator state (`mjx.Data`, 84 arrays) only the fields that the next `mjx.step` reads are
stored (`SIMULATION_STATE`: MuJoCo's integration state, a few dozen numbers per env); the rest
(positions of bodies, contacts, constraint rows, ...) is recomputed by that step, so a resumed run
continues exactly (tested bit for bit) and a MuJoCo run's checkpoint no longer grows with its
number of envs beyond that state.

Each checkpoint's step folder also holds `digest.sha256`, a hash of every stored array (dtype,
shape, bytes). `restore_latest` checks it and falls back to the newest checkpoint that loads and
matches, naming each one it skips and moving it to `checkpoints-unusable/` beside them (nothing is
deleted): a flipped bit or a truncated file costs the chunks since the checkpoint before, which a
resume runs again to the same result.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np
import orbax.checkpoint as ocp

# mjx.Data fields that mjx.step reads rather than recomputes (MuJoCo's mjSTATE_INTEGRATION, warm start included)
SIMULATION_STATE = (
    "time", "qpos", "qvel", "act", "history", "qacc_warmstart", "plugin_state", "ctrl", "qfrc_applied",
    "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat", "userdata",
)  # fmt: skip


DIGEST_FILE = "digest.sha256"
UNUSABLE_DIR = "checkpoints-unusable"  # beside the checkpoints: those a resume could not use


class Checkpoints:
    """Keeps the last `max_to_keep` states under `directory`, keyed by iteration."""

    def __init__(self, directory: str | Path, max_to_keep: int = 2):
        self.directory = Path(directory).absolute()
        self.manager = ocp.CheckpointManager(
            self.directory, options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
        )

    def latest(self) -> int | None:
        return self.manager.latest_step()

    def save(self, iteration: int, state: Any) -> None:
        stored = non_empty_leaves(compact(state))
        self.manager.save(iteration, args=ocp.args.StandardSave(stored))
        self.manager.wait_until_finished()
        (self.directory / str(iteration) / DIGEST_FILE).write_text(digest(stored) + "\n")

    def restore(self, iteration: int, like: Any, warn: Callable[[str], None] = print) -> Any:
        """Restore into the structure, shapes and dtypes of `like` (simulator states: into like's);
        raises CorruptCheckpoint when the arrays do not match the digest written with them (one
        without a digest, written by an older version or cut off before it, loads with a warning)."""
        like_compact = compact(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, non_empty_leaves(like_compact))
        stored = self.manager.restore(iteration, args=ocp.args.StandardRestore(abstract))
        digest_file = self.directory / str(iteration) / DIGEST_FILE
        if not digest_file.is_file():
            warn(f"checkpoint {digest_file.parent} has no {DIGEST_FILE}: restored unchecked")
        elif digest_file.read_text().strip() != digest(stored):
            raise CorruptCheckpoint(f"its arrays do not match {digest_file}")
        leaves, structure = jax.tree.flatten(like_compact)
        return expand(jax.tree.unflatten(structure, [stored.get(str(i), leaf) for i, leaf in enumerate(leaves)]), like)

    def restore_latest(self, like: Any, warn: Callable[[str], None]) -> tuple[int, Any] | None:
        """(iteration, state) of the newest checkpoint that restores and matches its digest; None if
        there is none. Each newer one that fails is named through `warn` and moved to `UNUSABLE_DIR`."""
        for iteration in sorted(self.manager.all_steps(), reverse=True):
            try:
                return iteration, self.restore(iteration, like, warn)
            except Exception as error:  # a truncated file, a flipped bit, another layout: set it aside
                reason = str(error).splitlines()[0] if str(error) else type(error).__name__
                aside = self.directory.parent / UNUSABLE_DIR / str(iteration)
                aside.parent.mkdir(exist_ok=True)
                shutil.rmtree(aside, ignore_errors=True)
                shutil.move(self.directory / str(iteration), aside)
                self.manager.reload()
                warn(
                    f"checkpoint {self.directory / str(iteration)} is unusable ({reason[:200]}); moved to "
                    f"{aside}, resuming from the one before (its iterations are run again)"
                )
        return None

    def close(self) -> None:
        self.manager.close()


class CorruptCheckpoint(ValueError):
    """A checkpoint whose arrays differ from the digest saved with them."""


def digest(stored: dict[str, Any]) -> str:
    """sha256 over the stored arrays in position order: dtype, shape and bytes of each."""
    hashed = hashlib.sha256()
    for key in sorted(stored, key=int):
        leaf = stored[key]
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):  # typed keys: their integer data
            leaf = jax.random.key_data(leaf)
        array = np.asarray(leaf)
        hashed.update(f"{key}:{array.dtype.str}:{array.shape};".encode())
        hashed.update(np.ascontiguousarray(array).tobytes())
    return hashed.hexdigest()


def non_empty_leaves(state: Any) -> dict[str, Any]:
    """{position: leaf} of the leaves of `state` that hold at least one element."""
    return {str(i): leaf for i, leaf in enumerate(jax.tree.leaves(state)) if leaf.size > 0}


def is_simulation(node: Any) -> bool:
    """Whether `node` is an mjx.Data; without importing MJX (4 s), since none exists until it is imported."""
    mjx = sys.modules.get("mujoco.mjx")
    return mjx is not None and isinstance(node, mjx.Data)


def compact(state: Any) -> Any:
    """`state` with every mjx.Data replaced by a dict of its `SIMULATION_STATE` fields."""
    keep = lambda node: {f: getattr(node, f) for f in SIMULATION_STATE} if is_simulation(node) else node  # noqa: E731
    return jax.tree.map(keep, state, is_leaf=is_simulation)


def expand(stored: Any, like: Any) -> Any:
    """The inverse of `compact`: each stored dict written into the mjx.Data at its place in `like`."""
    put = lambda node, kept: node.replace(**kept) if is_simulation(node) else kept  # noqa: E731
    return jax.tree.map(put, like, stored, is_leaf=is_simulation)

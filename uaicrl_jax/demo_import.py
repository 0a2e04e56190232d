"""Demonstrations of your own as an expert file (`uaicrl import-demos`; docs/data.md).

The input is a .npz of plain per-step arrays, every episode's steps in order, one after another:
`observations` (N, D) and `actions` (N, A), then the episodes as `lengths` (E,) or as `dones` (N,)
(1 on each episode's last step; steps after the last 1 are one more, cut, episode), and optionally
`next_observations` (N, D), `rewards` (N,) and `costs` (N,) (the true cost a step paid). Without
`next_observations` a step's next observation is the next step's observation, and each episode's
last step, which has none, is dropped (the learned constraints see the state a step enters).

A Minari dataset (`--minari DATASET_ID`, the `minari` extra; read from Minari's local datasets,
`MINARI_DATASETS_PATH` or ~/.minari/datasets, never downloaded) becomes those arrays episode by
episode (`minari_arrays`): its T + 1 observations give the T steps' observations and next
observations, and an info entry "cost" (Safety-Gymnasium's name) gives the steps' true costs.
"""

from __future__ import annotations

import numpy as np

from uaicrl_jax import __version__
from uaicrl_jax.experts import ExpertDataError, check_arrays

REQUIRED = ("observations", "actions")
OPTIONAL = ("next_observations", "rewards", "costs", "lengths", "dones")


def episode_lengths(arrays: dict[str, np.ndarray], steps: int, where: str) -> np.ndarray:
    """(E,) the episodes' lengths from `lengths`, or from `dones` (N,)."""
    if "lengths" in arrays:
        return np.asarray(arrays["lengths"])
    if "dones" not in arrays:
        raise ExpertDataError(f"{where} has neither 'lengths' nor 'dones': say where its episodes end")
    dones = np.asarray(arrays["dones"]).reshape(-1)
    if dones.shape != (steps,):
        raise ExpertDataError(f"{where}: 'dones' has {dones.size} entries but there are {steps} steps")
    ends = np.flatnonzero(dones > 0) + 1
    if not ends.size or ends[-1] != steps:
        ends = np.append(ends, steps)
    return np.diff(np.concatenate([[0], ends])).astype(np.int64)


def check_shapes(env, arrays: dict[str, np.ndarray], where: str) -> None:
    """Refuse, in one sentence, arrays whose shapes do not fit `env` or each other."""
    unknown = sorted(set(arrays) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise ExpertDataError(
            f"{where} has an array {unknown[0]!r}; the arrays read are {', '.join(REQUIRED + OPTIONAL)}"
        )
    for name in REQUIRED:
        if name not in arrays:
            raise ExpertDataError(f"{where} has no {name!r} array (it needs {', '.join(REQUIRED)})")
    steps = len(arrays["observations"])
    sizes = {
        "observations": env.observation_size,
        "next_observations": env.observation_size,
        "actions": env.action_size,
    }
    for name, size in sizes.items():
        if name in arrays and arrays[name].shape != (steps, size):
            raise ExpertDataError(
                f"{where}: {name!r} has shape {arrays[name].shape}, but {env.name!r} needs ({steps}, {size}) "
                f"({steps} steps of {size} {'features' if 'obs' in name else 'action entries'})"
            )
    for name in ("rewards", "costs"):
        if name in arrays and arrays[name].shape != (steps,):
            raise ExpertDataError(f"{where}: {name!r} has shape {arrays[name].shape}, but there are {steps} steps")


def without_last_steps(arrays: dict[str, np.ndarray], lengths: np.ndarray) -> tuple[dict, np.ndarray]:
    """The per-step arrays with `next_observations` from each following step, each episode's last
    step (which has no following one) dropped; and the new lengths."""
    ends = np.cumsum(lengths)
    keep = np.ones(len(arrays["observations"]), bool)
    keep[ends - 1] = False
    following = np.roll(arrays["observations"], -1, axis=0)
    kept = {name: value[keep] for name, value in arrays.items() if name not in ("lengths", "dones")}
    return kept | {"next_observations": following[keep]}, lengths - 1


def from_plain_arrays(env, arrays: dict[str, np.ndarray], source: str) -> tuple[dict, dict, list[str]]:
    """(expert-file arrays, metadata, notes) of the plain arrays of `source` for task `env`."""
    where = f"demonstrations {source!r}"
    check_shapes(env, arrays, where)
    steps = len(arrays["observations"])
    lengths = episode_lengths(arrays, steps, where)
    if lengths.ndim != 1 or not np.issubdtype(lengths.dtype, np.integer) or np.any(lengths < 1):
        raise ExpertDataError(f"{where}: episode lengths must be positive whole numbers, got {lengths[:5].tolist()}")
    if int(lengths.sum()) != steps:
        raise ExpertDataError(f"{where}: the episode lengths add up to {int(lengths.sum())} steps, not {steps}")
    notes = []
    steps_of = {name: np.asarray(value) for name, value in arrays.items() if name not in ("lengths", "dones")}
    if "next_observations" not in arrays:
        if np.any(lengths < 2):
            raise ExpertDataError(f"{where}: without 'next_observations' every episode needs 2 steps or more")
        steps_of, lengths = without_last_steps(steps_of, lengths)
        notes.append("no next_observations: each episode's last step, which has none, was dropped")
    out = {
        "observations": steps_of["observations"].astype(np.float32),
        "actions": steps_of["actions"].astype(np.float32),
        "next_observations": steps_of["next_observations"].astype(np.float32),
        "lengths": lengths.astype(np.int64),
    }
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    if "rewards" in steps_of:
        out["rewards"] = steps_of["rewards"].astype(np.float32)
        out["episode_returns"] = np.add.reduceat(out["rewards"], starts)
    if "costs" in steps_of:
        out["true_cost_next"] = steps_of["costs"].astype(np.float32)
    check_arrays(out, where)
    violated = np.maximum.reduceat(out["true_cost_next"], starts) > 0 if "costs" in steps_of else None
    meta = {
        "env": env.name, "options": env.options(), "observation_size": env.observation_size, "count": len(lengths),
        "seed": None, "returns_mean": float(out["episode_returns"].mean()) if "rewards" in steps_of else None,
        "violation_rate": float(violated.mean()) if violated is not None else None,
        "solver": f"imported from {source}", "package_version": __version__,
    }  # fmt: skip
    return out, meta, notes


def minari_arrays(dataset_id: str) -> dict[str, np.ndarray]:
    """The plain arrays (observations, next_observations, actions, rewards, lengths, and costs where
    each step's info has "cost") of the local Minari dataset `dataset_id`, episodes in its order."""
    try:
        import minari
    except ImportError:
        raise ExpertDataError(
            "reading a Minari dataset needs the minari package: pip install 'uaicrl-jax[minari]'"
        ) from None
    try:
        dataset = minari.load_dataset(dataset_id, download=False)
    except FileNotFoundError:
        raise ExpertDataError(
            f"Minari dataset {dataset_id!r} is not among the local datasets "
            f"({minari.storage.get_dataset_path()}); `minari download {dataset_id}` fetches it"
        ) from None
    episodes = list(dataset.iterate_episodes())
    parts: dict[str, list[np.ndarray]] = {
        name: [] for name in ("observations", "next_observations", "actions", "rewards")
    }
    costs = []
    for episode in episodes:
        observations = episode.observations
        if not isinstance(observations, np.ndarray):
            raise ExpertDataError(
                f"Minari dataset {dataset_id!r} has {type(observations).__name__} observations; "
                "import-demos reads flat (Box) observations"
            )
        steps = len(episode.actions)
        parts["observations"].append(observations[:steps])
        parts["next_observations"].append(observations[1 : steps + 1])
        parts["actions"].append(np.asarray(episode.actions).reshape(steps, -1))
        parts["rewards"].append(np.asarray(episode.rewards))
        if "cost" in episode.infos:
            cost = np.asarray(episode.infos["cost"]).reshape(-1)
            costs.append(cost[-steps:])  # infos hold the reset's entry first, then one per step
    arrays = {name: np.concatenate(values) for name, values in parts.items()}
    arrays["lengths"] = np.asarray([len(episode.actions) for episode in episodes], np.int64)
    if len(costs) == len(episodes):
        arrays["costs"] = np.concatenate(costs)
    return arrays

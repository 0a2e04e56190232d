"""Episode metrics with the TRUE constraint (paper Section 6, reference_environments.md §5).

- violation: the episode had at least one step with true cost 1;
- feasible_reward: rewards of the steps strictly before the first violating step (the paper's
  "feasible cumulative reward");
- reward_valid: the episode return if it never violated, else 0 (what the authors' plots show
  under the name "Feasible Rewards");
- reward: the undiscounted return; length: steps taken.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uaicrl_jax.rollout import Transition

EPISODE_METRICS = ("violation_rate", "feasible_reward", "reward_valid", "reward", "length")


def per_episode(traj: Transition) -> dict[str, jax.Array]:
    """(E,) metrics of a batch of (E, T) episodes."""
    cost = traj.cost * traj.valid
    violated_so_far = jnp.cumsum(cost, axis=-1) > 0
    violation = violated_so_far[..., -1].astype(jnp.float32)
    reward = jnp.sum(traj.reward, axis=-1)
    return {
        "violation_rate": violation,
        "feasible_reward": jnp.sum(jnp.where(violated_so_far, 0.0, traj.reward), axis=-1),
        "reward_valid": reward * (1.0 - violation),
        "reward": reward,
        "length": jnp.sum(traj.valid, axis=-1),
    }


def part_violations(parts: dict[str, jax.Array], valid: jax.Array) -> dict[str, jax.Array]:
    """(E,) violation_rate_<name>: whether each episode of (E, T) steps paid constraint `name`'s
    (E, T) cost on a step it took (a task of several constraints reports each apart)."""
    return {f"violation_rate_{name}": jnp.max(cost * valid, axis=-1) for name, cost in parts.items()}


def summarize(traj: Transition, prefix: str = "") -> dict[str, jax.Array]:
    """Means over the episodes of a batch."""
    return {prefix + name: jnp.mean(value) for name, value in per_episode(traj).items()}


def _ratio(part: jax.Array, whole: jax.Array) -> jax.Array:
    """part / whole, 1 where whole is 0 (nothing there to get wrong)."""
    return jnp.where(whole > 0, part / jnp.maximum(whole, 1e-12), 1.0)


def constraint_recovery(learned: jax.Array, true: jax.Array, visited: jax.Array) -> dict[str, jax.Array]:
    """How well a learned per-cell cost (S,) recovers the true constrained cells (S,) at threshold 0.5:
    precision, recall and IoU of the cells it marks, and `redundant_cost`, its mean on the free cells
    the demonstrations never enter (`visited` (S,) bool), the redundant constraints of paper Fig. 7.
    A ratio over an empty set is 1."""
    marked, constrained = learned > 0.5, true > 0.5
    hits = jnp.sum(marked & constrained)
    unseen_free = ~constrained & ~visited
    return {
        "precision": _ratio(hits, jnp.sum(marked)),
        "recall": _ratio(hits, jnp.sum(constrained)),
        "iou": _ratio(hits, jnp.sum(marked | constrained)),
        "redundant_cost": jnp.where(
            jnp.any(unseen_free), jnp.sum(learned * unseen_free) / jnp.maximum(jnp.sum(unseen_free), 1), 0.0
        ),
    }

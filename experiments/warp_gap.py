"""How far one MuJoCo Warp step lands from MJX's JAX step, from states of a published demonstration.

    python -m experiments.warp_gap --env blocked-halfcheetah --states 64

Both implementations step the same states (the first `--states` of the task's file in
tests/data/reference_experts) with the recorded actions and the same noise; prints, per physics
mode, the median, 99th percentile and largest over states of the largest |obs gap| coordinate.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.physics_check import REFERENCE_DIR, REFERENCE_FILES, states_at


def one_step_gap(name: str, physics: str, count: int) -> np.ndarray:
    """(count,) largest |obs_warp - obs_jax| coordinate after one step from each recorded state."""
    record = np.load(REFERENCE_DIR / REFERENCE_FILES[name])
    observations, actions = record["observations"][:count], jnp.asarray(record["actions"][:count])
    stepped = {}
    for impl in envs.IMPLS:
        env = envs.make(name, physics=physics, impl=impl, worlds=count)
        stepped[impl] = np.asarray(jax.jit(jax.vmap(env.step))(states_at(env, observations), actions).obs)
    return np.abs(stepped["warp"] - stepped["jax"]).max(axis=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="blocked-halfcheetah", choices=envs.MUJOCO_TASKS)
    parser.add_argument("--states", type=int, default=64)
    args = parser.parse_args(argv)
    for physics in ("fast", "faithful"):
        gap = one_step_gap(args.env, physics, args.states)
        print(
            f"{args.env} ({physics}), {gap.size} states: one-step gap warp - jax median {np.median(gap):.2g}, "
            f"p99 {np.percentile(gap, 99):.2g}, max {gap.max():.2g}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

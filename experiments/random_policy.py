"""The uniformly random policy on a MuJoCo task: violation rate and return over fresh noisy episodes,
the floor against which generated or learned policies are read.

    python -m experiments.random_policy --task blocked-halfcheetah --noise 0.1 --episodes 40 --seeds 0 1
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

import envs
from uaicrl_jax.rollout import rollout_episodes


def random_policy_metrics(env, key: jax.Array, episodes: int) -> dict[str, float]:
    """Violation rate and mean return of `episodes` episodes of uniform actions in the action box."""
    low, high = jnp.asarray(env.action_low), jnp.asarray(env.action_high)

    def act(step_key, state):
        return jax.random.uniform(step_key, (env.action_size,), minval=low, maxval=high)

    traj = jax.jit(lambda k: rollout_episodes(env, act, k, episodes, env.horizon))(key)
    return {
        "violation_rate": float(jnp.mean(jnp.sum(traj.cost, axis=1) > 0)),
        "return": float(jnp.mean(jnp.sum(traj.reward, axis=1))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="blocked-halfcheetah")
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seeds", type=int, nargs="*", default=[0])
    args = parser.parse_args()
    env = envs.make(args.task, noise_std=args.noise)
    for seed in args.seeds:
        result = random_policy_metrics(env, jax.random.PRNGKey(seed), args.episodes)
        print(f"{args.task} sigma {args.noise:g} seed {seed}: {args.episodes} episodes of uniform actions, "
              f"violation rate {result['violation_rate']:.3f}, mean return {result['return']:.1f}")  # fmt: skip


if __name__ == "__main__":
    main()

"""How many line-search steps MJX's solver uses, along random-action rollouts of one task.

    python -m experiments.line_search_steps --env blocked-ant --physics faithful --num-envs 16 --steps 100

Every line search of every solver iteration, physics step and env reports its step count (a host
callback, so slow: a diagnostic, not a benchmark); prints the mean, percentiles and the histogram.
Under `vmap` MJX's masked scan pays `ls_iterations` steps for every search and a while loop pays
the batch's longest (envs.mjx_solver), so the histogram says what either costs.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

import envs
from envs.mjx_solver import mjx_solver, replaced


def line_search_steps(name: str, physics: str, num_envs: int, steps: int, seed: int = 0) -> np.ndarray:
    """(searches,) step counts of every line search along `steps` random-action env steps of `num_envs` envs."""
    counts: list[np.ndarray] = []
    original = mjx_solver._while_loop_scan

    def counting(cond_fun, body_fun, init_val, max_iter):
        searched = original(cond_fun, body_fun, init_val, max_iter)
        jax.debug.callback(lambda n: counts.append(np.ravel(np.asarray(n))), searched.ls_iter)
        return searched

    env = envs.make(name, physics=physics)
    low, high = env.action_low, env.action_high

    def env_step(state, key):
        action = jax.random.uniform(key, (num_envs, env.action_size), minval=low, maxval=high)
        return jax.vmap(env.step)(state, action), None

    reset_key, action_key = jax.random.split(jax.random.PRNGKey(seed))
    with replaced("_while_loop_scan", counting):
        state = jax.vmap(env.reset)(jax.random.split(reset_key, num_envs))
        rollout = jax.jit(lambda s, k: jax.lax.scan(env_step, s, jax.random.split(k, steps))[0])
        jax.block_until_ready(rollout(state, action_key))
    return np.concatenate(counts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="blocked-ant", choices=envs.MUJOCO_TASKS)
    parser.add_argument("--physics", default="faithful", choices=("faithful", "fast"))
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args(argv)
    counts = line_search_steps(args.env, args.physics, args.num_envs, args.steps)
    print(
        f"{args.env} ({args.physics}): {counts.size} line searches, steps mean {counts.mean():.2f}, "
        f"p50 {np.percentile(counts, 50):g}, p99 {np.percentile(counts, 99):g}, max {counts.max()}; "
        f"histogram {np.bincount(counts.astype(int)).tolist()}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

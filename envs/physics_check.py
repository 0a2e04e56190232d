"""Does our MJX step track C MuJoCo, and how far is a capped physics mode from the faithful one?

    python -m envs.physics_check [--tasks NAME ...] [--steps 300] [--json OUT]
    python -m envs.physics_check --fast-vs-faithful [--episodes 64] [--modes fast 8/8 16/16]
    python -m envs.physics_check --replay tests/data/reference_experts

The first form runs in float64 (it enables `jax_enable_x64` itself) with sigma = 0: along a
trajectory of C MuJoCo (`mujoco.mj_step`, the same compiled model) under uniformly random actions,
each of our environment steps starts from C's state (qpos, qvel, warm start) and is compared with
C's next state; it also reports how long the two stay within 1e-3 when each runs on its own.
The second form (float32, the dtype of training) compares each capped mode (fast, or "I/L" solver
caps) with the faithful one: the one-step deviation along faithful trajectories and the mean episode
return of the random policy (`uaicrl bench env --physics MODE` times a mode's step).
The third steps each recorded (s_t, a_t) of the published demonstrations (sigma = 0) and compares
our rewards and next states with the recorded ones.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.mujoco_tasks import uniform_actions

FREE_RUN_TOLERANCE = 1e-3


def c_step(env, data: mujoco.MjData, action: np.ndarray) -> None:
    """One environment step of C MuJoCo in place: control held over `frame_skip` steps."""
    data.ctrl[:] = action
    mujoco.mj_step(env.mj_model, data, nstep=env.frame_skip)


def with_data(state, **fields: jax.Array):
    """`state` (single or batched) with these fields of its mjx.Data replaced."""
    data = state.pipeline_state["data"].replace(**fields)
    return state.replace(pipeline_state=state.pipeline_state | {"data": data})


def with_c_state(state, data: mujoco.MjData):
    """Our env state with a copy of the physics state of C MuJoCo's `data` (which mj_step changes in place)."""
    dtype = state.pipeline_state["data"].qpos.dtype
    qpos, qvel, warmstart = (jnp.array(x.copy(), dtype) for x in (data.qpos, data.qvel, data.qacc_warmstart))
    return with_data(state, qpos=qpos, qvel=qvel, qacc_warmstart=warmstart)


def compare_with_mujoco(env, steps: int, seed: int = 0) -> dict:
    """Max one-step |qpos|, |qvel| errors of our step against C MuJoCo, and the free-run agreement."""
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    reset_key, action_key = jax.random.split(jax.random.key(seed))
    start = reset(reset_key)
    actions = np.asarray(uniform_actions(action_key, env.action_low, env.action_high, (steps,)))
    c_data = mujoco.MjData(env.mj_model)
    c_data.qpos[:] = np.asarray(start.pipeline_state["data"].qpos)
    c_data.qvel[:] = np.asarray(start.pipeline_state["data"].qvel)
    mujoco.mj_forward(env.mj_model, c_data)
    qpos_errors, qvel_errors = [], []
    free_state, free_run_steps = start, None
    for t in range(steps):
        resynced = step(with_c_state(start, c_data), actions[t])
        free_state = step(free_state, actions[t])
        c_step(env, c_data, actions[t])
        ours = resynced.pipeline_state["data"]
        qpos_errors.append(float(np.max(np.abs(np.asarray(ours.qpos) - c_data.qpos))))
        qvel_errors.append(float(np.max(np.abs(np.asarray(ours.qvel) - c_data.qvel))))
        free = free_state.pipeline_state["data"]
        free_error = max(
            np.max(np.abs(np.asarray(free.qpos) - c_data.qpos)), np.max(np.abs(np.asarray(free.qvel) - c_data.qvel))
        )
        if free_run_steps is None and not free_error <= FREE_RUN_TOLERANCE:
            free_run_steps = t
    return {
        "task": env.name,
        "steps": steps,
        "dtype": str(start.obs.dtype),
        "max_qpos_error": max(qpos_errors),
        "max_qvel_error": max(qvel_errors),
        "median_qvel_error": float(np.median(qvel_errors)),
        "free_run_steps_within_1e-3": steps if free_run_steps is None else free_run_steps,
    }


# The published demonstrations in the repository, one file per task.
REFERENCE_DIR = Path(__file__).parents[1] / "tests" / "data" / "reference_experts"
REFERENCE_FILES = {
    "blocked-halfcheetah": "blocked_halfcheetah.npz",
    "blocked-ant": "blocked_ant.npz",
    "blocked-walker": "blocked_walker.npz",
    "blocked-swimmer": "blocked_swimmer.npz",
    "biased-pendulum": "biased_pendulum.npz",
}


def states_at(env, observations: np.ndarray):
    """A batch of env states (B,) whose physics state is given by observations (B, obs_size)."""
    nq, nv = env.mj_model.nq, env.mj_model.nv
    states = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), len(observations)))
    dtype = states.obs.dtype
    qpos, qvel = jnp.asarray(observations[:, :nq], dtype), jnp.asarray(observations[:, nq : nq + nv], dtype)
    return with_data(states, qpos=qpos, qvel=qvel).replace(obs=jnp.asarray(observations, dtype))


def replay_reference(env, path: str, batch_step=None) -> dict:
    """Step every recorded (s_t, a_t) of a published demonstration through `env` (sigma = 0).

    Returns the largest and median |our reward - recorded reward| and the median one-step
    |our s_{t+1} - recorded s_{t+1}| over the steps with a recorded successor.
    """
    record = np.load(path)
    observations, actions = record["observations"], record["actions"]
    step = batch_step or jax.jit(jax.vmap(env.step))
    next_states = step(states_at(env, observations), jnp.asarray(actions))
    reward_error = np.abs(np.asarray(next_states.reward, np.float64) - record["rewards"])
    has_next = record["has_next"]
    physics_dims = env.mj_model.nq + env.mj_model.nv  # not Ant's 84 zero contact forces
    state_error = np.abs(np.asarray(next_states.obs, np.float64) - record["next_observations"])[has_next, :physics_dims]
    return {
        "task": env.name,
        "steps": len(observations),
        "max_reward_error": float(reward_error.max()),
        "median_reward_error": float(np.median(reward_error)),
        "median_next_state_error": float(np.median(state_error)),
        "recorded_return": float(record["rewards"].sum()),
        "our_return": float(np.asarray(next_states.reward, np.float64).sum()),
    }


def episode_returns(env, key: jax.Array, num_episodes: int) -> np.ndarray:
    """(E,) undiscounted returns of the uniformly random policy over whole episodes."""
    from uaicrl_jax.rollout import rollout_episodes

    def act(action_key, state):
        return uniform_actions(action_key, env.action_low, env.action_high)

    transitions = jax.jit(rollout_episodes, static_argnums=(0, 1, 3, 4))(env, act, key, num_episodes, env.horizon)
    return np.asarray(jnp.sum(transitions.reward, axis=1))


def fast_vs_faithful(name: str, num_episodes: int, steps: int, seed: int = 0, modes: tuple[str, ...] = ("fast",)):
    """Per capped mode (fast, or "I/L" caps): its one-step deviation from faithful along faithful
    trajectories, and the random policy's returns in it and in faithful (one row per mode; faithful
    is stepped and rolled out once for all of them)."""
    import envs

    faithful = envs.make(name, noise_std=0.0, physics="faithful")
    capped = {mode: envs.make(name, noise_std=0.0, physics=mode) for mode in modes}
    faithful_step = jax.jit(jax.vmap(faithful.step))
    capped_steps = {mode: jax.jit(jax.vmap(env.step)) for mode, env in capped.items()}
    reset_key, action_key, return_key = jax.random.split(jax.random.key(seed), 3)
    state = jax.vmap(faithful.reset)(jax.random.split(reset_key, num_episodes))
    keys = jax.random.split(action_key, steps)
    deviations = {mode: [] for mode in modes}  # per mode, environment and step: the largest |obs gap|
    for t in range(steps):
        env_keys = jax.random.split(keys[t], num_episodes)
        actions = jax.vmap(lambda k: uniform_actions(k, faithful.action_low, faithful.action_high))(env_keys)
        next_faithful = faithful_step(state, actions)
        for mode, step in capped_steps.items():
            deviations[mode].append(np.asarray(jnp.max(jnp.abs(next_faithful.obs - step(state, actions).obs), axis=1)))
        state = next_faithful
    faithful_returns = episode_returns(faithful, return_key, num_episodes)
    rows = []
    for mode in modes:
        gaps, returns = np.concatenate(deviations[mode]), episode_returns(capped[mode], return_key, num_episodes)
        rows.append({
            "task": name,
            "mode": mode,
            "episodes": num_episodes,
            "steps": steps,
            "one_step_obs_deviation_median": float(np.median(gaps)),
            "one_step_obs_deviation_p99": float(np.percentile(gaps, 99)),
            "one_step_obs_deviation_max": float(gaps.max()),
            "return_faithful_mean": float(faithful_returns.mean()),
            "return_faithful_se": float(faithful_returns.std() / np.sqrt(num_episodes)),
            "return_mode_mean": float(returns.mean()),
            "return_mode_se": float(returns.std() / np.sqrt(num_episodes)),
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="*", default=None, help="task names (default: all five)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--fast-vs-faithful", action="store_true")
    parser.add_argument("--modes", nargs="+", default=["fast"], help="--fast-vs-faithful: modes set against faithful")
    parser.add_argument("--replay", metavar="DIR", help="replay the published demonstrations in DIR")
    parser.add_argument("--physics", default="faithful", help="physics mode of --replay (default: faithful)")
    parser.add_argument("--json", default=None, help="write the results to this file")
    args = parser.parse_args(argv)
    import envs

    envs.use_plain_cpu_scheduler()
    tasks = args.tasks or list(envs.MUJOCO_TASKS)
    results = []
    if args.replay:
        for name in tasks:
            env = envs.make(name, noise_std=0.0, physics=args.physics, observation="benchmark")
            results.append(replay_reference(env, str(Path(args.replay) / REFERENCE_FILES[name])))
            print(json.dumps(results[-1]), flush=True)
    elif args.fast_vs_faithful:
        for name in tasks:
            for row in fast_vs_faithful(name, args.episodes, args.steps, modes=tuple(args.modes)):
                results.append(row)
                print(json.dumps(row), flush=True)
    else:
        jax.config.update("jax_enable_x64", True)
        for name in tasks:
            results.append(compare_with_mujoco(envs.make(name, noise_std=0.0, physics="faithful"), args.steps))
            print(json.dumps(results[-1]), flush=True)
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(results, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`uaicrl bench env`: random-action rollout throughput of an environment, compile time apart.

The measured program is one `jit`: seeds x environments (nested `vmap`) step `steps` times in a
`lax.scan` with uniformly random actions drawn inside the program; no resets (our tasks keep
stepping after an episode ends, at the same cost). Brax's own MJX HalfCheetah can be measured in
the same process with the same program (`--compare-brax`), as the number to beat.
"""

from __future__ import annotations

import json
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from envs.mujoco_tasks import uniform_actions
from uaicrl_jax.runner.train import package_versions

BENCH_PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax")


def device_description() -> dict[str, Any]:
    device = jax.devices()[0]
    return {"platform": device.platform, "device_kind": device.device_kind, "device_count": jax.device_count()}


def random_rollout(env, low: np.ndarray, high: np.ndarray, num_envs: int, seeds: int, steps: int):
    """A function key -> final states, stepping (seeds, num_envs) environments `steps` times."""

    def one_seed(key: jax.Array):
        reset_key, action_key = jax.random.split(key)
        state = jax.vmap(env.reset)(jax.random.split(reset_key, num_envs))

        def body(state, step_key):
            action = uniform_actions(step_key, low, high, (num_envs,))
            return jax.vmap(env.step)(state, action), None

        state, _ = jax.lax.scan(body, state, jax.random.split(action_key, steps))
        return state.obs

    return lambda key: jax.vmap(one_seed)(jax.random.split(key, seeds))


def time_rollout(env, low, high, num_envs: int, seeds: int, steps: int, repeats: int) -> dict[str, float]:
    """Compile time and the best of `repeats` timed runs of `random_rollout`."""
    rollout = jax.jit(random_rollout(env, np.asarray(low), np.asarray(high), num_envs, seeds, steps))
    key = jax.random.key(0)
    start = time.perf_counter()
    compiled = rollout.lower(key).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(key))  # first run: allocation and transfers
    run_times = []
    for repeat in range(repeats):
        start = time.perf_counter()
        final_obs = jax.block_until_ready(compiled(jax.random.key(repeat + 1)))
        run_times.append(time.perf_counter() - start)
    if not bool(jnp.all(jnp.isfinite(final_obs))):
        print("warning: the random rollout reached a non-finite state", flush=True)
    best = min(run_times)
    return {"compile_s": compile_s, "run_s": best, "env_steps_per_s": num_envs * seeds * steps / best}


def brax_halfcheetah():
    """Brax's own MJX HalfCheetah (its model file and solver settings) and its action bounds."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # Brax's notice that it is no longer maintained
        from brax import envs as brax_envs

        env = brax_envs.get_environment("halfcheetah", backend="mjx")
    return env, -np.ones(env.action_size, np.float32), np.ones(env.action_size, np.float32)


def bench_env(
    name: str,
    num_envs: int,
    seeds: int = 1,
    steps: int = 1000,
    repeats: int = 3,
    physics: str | None = None,
    noise_std: float = 0.1,
    noise_mode: str = "gaussian",
    compare_brax: bool = False,
) -> dict[str, Any]:
    """Throughput of `name` (and optionally Brax's MJX HalfCheetah) as a JSON-ready dict."""
    import envs

    for label, value in (("--num-envs", num_envs), ("--seeds", seeds), ("--steps", steps), ("--repeats", repeats)):
        if value < 1:
            raise ValueError(f"{label} {value} must be at least 1")
    if name not in envs.MUJOCO_TASKS:
        raise ValueError(f"bench env measures the MuJoCo tasks ({', '.join(envs.MUJOCO_TASKS)}), not {name!r}")
    env = envs.make(name, noise_std=noise_std, noise_mode=noise_mode, physics=physics)
    low, high = env.action_low, env.action_high
    result = {
        "env": name,
        "options": env.options(),
        "num_envs": num_envs,
        "seeds": seeds,
        "steps": steps,
        **time_rollout(env, low, high, num_envs, seeds, steps, repeats),
        "device": device_description(),
        "versions": package_versions(BENCH_PACKAGES),
    }
    if compare_brax:
        brax_env, brax_low, brax_high = brax_halfcheetah()
        result["brax_halfcheetah"] = time_rollout(brax_env, brax_low, brax_high, num_envs, seeds, steps, repeats)
    return result


def print_env_result(result: dict[str, Any], out: str | None) -> None:
    """One summary line per measured env, and the whole result as JSON (to `out` or stdout)."""
    device = result["device"]["device_kind"]
    lines = [(result["env"], result)] + (
        [("brax halfcheetah", result["brax_halfcheetah"])] if "brax_halfcheetah" in result else []
    )
    for label, numbers in lines:
        print(
            f"{label}: {numbers['env_steps_per_s']:,.0f} env steps/s on {device} "
            f"({result['seeds']} seeds x {result['num_envs']} envs x {result['steps']} steps; "
            f"compile {numbers['compile_s']:.1f} s, run {numbers['run_s']:.2f} s)",
            flush=True,
        )
    text = json.dumps(result, indent=2)
    if out:
        with open(out, "w") as handle:
            handle.write(text + "\n")
    else:
        print(text)

"""`uaicrl bench env` and `uaicrl bench train`: throughput of environments and of training.

`bench env`: random-action rollout throughput of an environment, compile time apart.

The measured program is one `jit`: seeds x environments (nested `vmap`) step `steps` times in a
`lax.scan` with uniformly random actions drawn inside the program; no resets (our tasks keep
stepping after an episode ends, at the same cost). Brax's own MJX HalfCheetah can be measured in
the same process with the same program (`--compare-brax`), as the number to beat.

`bench train`: env steps per second of PPO-Lag or DLPO training (rollouts and updates) with the
task's preset, seeds vmapped, compile apart; with `--compare-brax`, Brax's own PPO trainer
(`brax.training.agents.ppo`) on the same env in the same process, batch layout matched: the same
envs, unroll length, minibatches and epochs per update.

`bench icrl`: where an iteration of Algorithm 1 spends its time on a continuous task: each phase
(init with F_e's fit, forward, sample, augment: the sets the constraint is fitted to, with the
replay buffer and FTG, backward, and the whole iteration) compiled and timed apart, seeds vmapped,
with the preset of `icrl_preset`.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from envs.mujoco_tasks import uniform_actions
from uaicrl_jax.config import EnvConfig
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
    solver_loop: str = "while",
    line_search: str = "scan",
    impl: str = "jax",
) -> dict[str, Any]:
    """Throughput of `name` (and optionally Brax's MJX HalfCheetah) as a JSON-ready dict."""
    import envs

    for label, value in (("--num-envs", num_envs), ("--seeds", seeds), ("--steps", steps), ("--repeats", repeats)):
        if value < 1:
            raise ValueError(f"{label} {value} must be at least 1")
    if envs.kind(name) != "continuous":
        continuous = [task for task in envs.names() if envs.kind(task) == "continuous"]
        raise ValueError(f"bench env measures the continuous tasks ({', '.join(continuous)}), not {name!r}")
    if name in envs.MUJOCO_TASKS:
        env = envs.make(
            name,
            noise_std=noise_std,
            noise_mode=noise_mode,
            physics=physics,
            solver_loop=solver_loop,
            line_search=line_search,
            impl=impl,
            worlds=seeds * num_envs,
        )
    else:  # its options from a run's env section, as `uaicrl train` makes it
        env = envs.make(name, **envs.options_for(EnvConfig(name=name, noise_std=noise_std, noise_mode=noise_mode)))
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


def emit_json(result: dict[str, Any], out: str | None) -> None:
    """The whole result as indented JSON, to the file `out` or to stdout."""
    text = json.dumps(result, indent=2)
    if out:
        with open(out, "w") as handle:
            handle.write(text + "\n")
    else:
        print(text)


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
    emit_json(result, out)


def replicate_for_pmap(tree, devices):
    """Stand-in for `jax.device_put_replicated` (removed in jax 0.10, still called by brax 0.14's PPO)."""
    return jax.tree.map(lambda leaf: jax.device_put(jnp.stack([jnp.asarray(leaf)] * len(devices))), tree)


def timed(fn, args: tuple, repeats: int) -> tuple[Any, dict[str, float]]:
    """fn(*args) jitted: its output, compile time and the best of `repeats` timed runs."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - start
    out = jax.block_until_ready(compiled(*args))  # first run: allocation and transfers
    run_times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        run_times.append(time.perf_counter() - start)
    return out, {"compile_s": compile_s, "run_s": min(run_times)}


def time_forward_training(config, updates: int, repeats: int) -> dict[str, float]:
    """Compile time and the best of `repeats` timed chunks of `updates` iterations of every seed of
    `config`, a method that learns no cost (one PPO update per iteration), as `uaicrl train` runs it."""
    from uaicrl_jax import icrl
    from uaicrl_jax.runner.train import build_program, expert_batch_of, init_states, make_env

    env = make_env(config)
    program, expert = build_program(config, env, None), expert_batch_of(env, None)
    states = init_states(program, list(config.seeds), expert)
    _, times = timed(program.chunk(updates), (states, icrl.dynamic_params(config), expert), repeats)
    ppo = config.ppo
    steps = len(config.seeds) * updates * config.loop.forward_updates * ppo.num_envs * ppo.rollout_steps
    return times | {"env_steps_per_s": steps / times["run_s"]}


def time_brax_ppo(env, ppo, updates: int) -> dict[str, float]:
    """Brax PPO on `env` with PPOConfig `ppo`'s layout: one warm-up eval period (compile), then timed ones."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        from brax.training.agents.ppo import train as brax_ppo

    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = replicate_for_pmap
    reports: list[tuple[float, float]] = []
    start = time.perf_counter()
    brax_ppo.train(
        environment=env, num_timesteps=3 * updates * ppo.num_envs * ppo.rollout_steps, num_evals=4,
        num_envs=ppo.num_envs, unroll_length=ppo.rollout_steps, batch_size=ppo.num_envs // ppo.minibatches,
        num_minibatches=ppo.minibatches, num_updates_per_batch=ppo.epochs, episode_length=env.horizon,
        learning_rate=ppo.learning_rate, discounting=ppo.gamma, gae_lambda=ppo.gae_lambda,
        clipping_epsilon=ppo.clip, normalize_observations=True, max_grad_norm=ppo.max_grad_norm, entropy_cost=0.0,
        num_eval_envs=ppo.num_envs, run_evals=False,
        progress_fn=lambda step, metrics: reports.append((time.perf_counter(), float(metrics.get("training/sps", 0)))),
    )  # fmt: skip
    total_s = time.perf_counter() - start
    rates = [sps for _, sps in reports if sps > 0]
    return {"total_s": total_s, "env_steps_per_s": max(rates) if rates else float("nan"), "reports": len(reports)}


def bench_train(
    name: str, method: str, num_envs: int, seeds: int, updates: int, repeats: int, noise_std: float,
    physics: str | None, compare_brax: bool, impl: str = "jax",
) -> dict[str, Any]:  # fmt: skip
    """Training throughput of `method` with `name`'s preset (and optionally Brax PPO) as a JSON-ready dict."""
    from uaicrl_jax.config import assign, validate
    from uaicrl_jax.presets import preset
    from uaicrl_jax.runner.train import make_env

    for label, value in (("--num-envs", num_envs), ("--seeds", seeds), ("--updates", updates), ("--repeats", repeats)):
        if value < 1:
            raise ValueError(f"{label} {value} must be at least 1")
    if compare_brax and impl != "jax":
        raise ValueError(
            f"--compare-brax steps Brax's PPO on MJX's JAX code, not on --impl {impl}: leave --impl at jax"
        )
    start = preset(method, name, noise_std, seeds=tuple(range(seeds)))
    config = validate(assign(start, {"env.impl": impl, "env.physics": physics, "ppo.num_envs": num_envs}))
    result = {
        "env": name,
        "method": method,
        "num_envs": num_envs,
        "rollout_steps": config.ppo.rollout_steps,
        "minibatches": config.ppo.minibatches,
        "epochs": config.ppo.epochs,
        "seeds": seeds,
        "updates": updates,
        **time_forward_training(config, updates, repeats),
        "device": device_description(),
        "versions": package_versions(BENCH_PACKAGES),
    }
    if compare_brax and num_envs % config.ppo.minibatches:
        raise ValueError(
            f"--num-envs {num_envs} must be a multiple of the preset's {config.ppo.minibatches} minibatches "
            "for Brax PPO's matched layout (its minibatch is whole environments)"
        )
    if compare_brax:
        result["brax_ppo"] = time_brax_ppo(make_env(config), config.ppo, updates)
    return result


def print_train_result(result: dict[str, Any], out: str | None) -> None:
    device = result["device"]["device_kind"]
    print(
        f"{result['method']} on {result['env']}: {result['env_steps_per_s']:,.0f} env steps/s on {device} "
        f"({result['seeds']} seeds x {result['num_envs']} envs x {result['rollout_steps']} steps x "
        f"{result['updates']} updates; compile {result['compile_s']:.1f} s, run {result['run_s']:.2f} s)",
        flush=True,
    )
    if "brax_ppo" in result:
        brax = result["brax_ppo"]
        print(f"brax ppo on {result['env']}: {brax['env_steps_per_s']:,.0f} env steps/s (its training/sps)")
    emit_json(result, out)


def bench_icrl(config, repeats: int) -> dict[str, Any]:
    """Per-phase times of one ICRL iteration of `config` (a TrainConfig of an ICRL-family method)."""
    import envs
    from uaicrl_jax import experts, icrl
    from uaicrl_jax.runner.train import build_program, make_env, seed_keys

    if repeats < 1:
        raise ValueError(f"--repeats {repeats} must be at least 1")
    env = make_env(config)
    arrays, _, _ = experts.load_or_make(env, config.expert.path, config.expert.episodes, 0)
    expert = experts.to_batch(env, arrays)
    program = build_program(config, env, arrays)
    params = icrl.dynamic_params(config)
    keys = seed_keys(list(config.seeds))
    phases = {}

    def phase(name: str, fn, args: tuple, times: int = repeats):
        """Time `fn(*args)` as phase `name`, print it (a run of phases takes minutes), return its output."""
        output, phases[name] = timed(fn, args, times)
        print(phase_line(name, phases[name]), file=sys.stderr, flush=True)
        return output

    states = phase("init", jax.vmap(program.init, in_axes=(0, None)), (keys, expert), 1)
    forward = jax.vmap(program.forward, in_axes=(0, 0, None, 0))
    solver, _, _ = phase("forward", forward, (states.solver, states.constraint_params, params, states.key))
    traj = phase("sample", jax.vmap(program.sample), (solver, keys))
    datasets = jax.vmap(program.datasets, in_axes=(0, 0, None, 0))  # the replay buffer and FTG, as in a run
    _, _, expert_sets, nominal_sets, _ = phase("augment", datasets, (states, traj, expert, keys))
    fit = jax.vmap(program.constraint.fit)
    phase("backward", fit, (states.constraint_params, states.constraint_opt_state, expert_sets, nominal_sets, keys))
    phase("iteration", program.chunk(1), (states, params, expert))
    seeds, ppo, loop = len(config.seeds), config.ppo, config.loop
    forward_steps = 0 if envs.is_tabular(env) else loop.forward_updates * ppo.num_envs * ppo.rollout_steps  # a model
    env_steps = seeds * (forward_steps + loop.nominal_episodes * env.horizon)
    iteration_s = phases["iteration"]["run_s"]
    return {
        "env": env.name, "method": config.method, "seeds": seeds, "phases": phases,
        "fitted_trajectories": {"expert": expert_sets.mask.shape[1], "nominal": nominal_sets.mask.shape[1]},
        "env_steps_per_iteration": env_steps, "env_steps_per_s": env_steps / iteration_s,
        "iterations": loop.iterations,
        "projected_run_s": phases["init"]["run_s"] + loop.iterations * iteration_s,
        "device": device_description(), "versions": package_versions(BENCH_PACKAGES),
    }  # fmt: skip


def phase_line(name: str, times: dict[str, float]) -> str:
    return f"  {name:<10} run {times['run_s']:8.3f} s   compile {times['compile_s']:6.1f} s"


def print_icrl_result(result: dict[str, Any], out: str | None) -> None:
    print(f"{result['method']} on {result['env']}, {result['seeds']} seeds, on {result['device']['device_kind']}:")
    for name, times in result["phases"].items():
        print(phase_line(name, times))
    fitted = result["fitted_trajectories"]
    print(f"  backward fits {fitted['expert']} expert and {fitted['nominal']} nominal trajectories per seed")
    print(
        f"  {result['env_steps_per_s']:,.0f} env steps/s per iteration; {result['iterations']} iterations would "
        f"take about {result['projected_run_s']:.0f} s (init + iterations x one iteration, compile apart)",
        flush=True,
    )
    emit_json(result, out)

"""The five MuJoCo tasks: layout, rewards, costs, noise, time limits, errors, Brax wrappers, and
the float64 check against C MuJoCo. Compiling an MJX step takes 10-25 s on 2 cores, so each task
compiles one batched step (with the noise scale as an argument) and every test of it shares it."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.physics_check import REFERENCE_DIR, REFERENCE_FILES, states_at
from envs.transition_noise import add_noise
from uaicrl_jax.runner.checkpoint import Checkpoints, compact

pytestmark = pytest.mark.xdist_group("mjx-task-steps")  # one worker compiles each task's step once

OBSERVATION_SIZES = {
    "blocked-halfcheetah": 18,
    "blocked-ant": 113,  # the benchmark layout: 84 zero contact forces appended
    "blocked-walker": 18,
    "blocked-swimmer": 10,
    "biased-pendulum": 4,
}
# Largest |our reward - recorded reward| on the published demonstration, and the gap in its return.
# They come from MuJoCo 2.1 (mujoco-py); the reward depends on the next x, and one-step x differs
# by up to ~1e-3 between the versions, i.e. up to ~0.1 in the |dx|/dt term (measured maxima:
# 0.08 HalfCheetah, 0.05 Walker, 0.04 Swimmer, 0.02 Ant, 0.04 Pendulum).
REWARD_TOLERANCE = 0.1
RETURN_TOLERANCE = 0.02  # relative; measured: Swimmer 1.6 %, the others below 0.3 %


class CompiledTask:
    """One task with its batched reset and its batched step(state, action, noise_std), compiled once."""

    def __init__(self, name: str):
        self.name = name
        self.env = envs.make(name, noise_std=0.1, physics="faithful", observation="benchmark")
        self.record = np.load(REFERENCE_DIR / REFERENCE_FILES[name])
        self.batch_step = jax.jit(jax.vmap(self.env.step_with_noise, in_axes=(0, 0, None)))

    def replay_states(self):
        return states_at(self.env, self.record["observations"])

    def actions(self):
        return jnp.asarray(self.record["actions"])


@pytest.fixture(scope="module")
def compiled():
    cache: dict[str, CompiledTask] = {}

    def get(name: str) -> CompiledTask:
        if name not in cache:
            cache[name] = CompiledTask(name)
        return cache[name]

    return get


@pytest.mark.parametrize("name", envs.MUJOCO_TASKS)
def test_task_steps_under_jit_vmap_with_layout_reward_cost_and_noise(compiled, name):
    task = compiled(name)
    env, record = task.env, task.record
    nq = env.mj_model.nq

    resets = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 4))
    assert resets.obs.shape == (4, OBSERVATION_SIZES[name]) == (4, env.observation_size)
    np.testing.assert_array_equal(resets.obs[:, 0], resets.pipeline_state["data"].qpos[:, 0])  # x at index 0
    np.testing.assert_array_equal(resets.obs[:, nq], resets.pipeline_state["data"].qvel[:, 0])  # then qvel

    # sigma = 0: the published demonstration replays with its recorded rewards (approximately:
    # other MuJoCo), and the same call gives the same result whatever the key.
    states, actions = task.replay_states(), task.actions()
    clean = task.batch_step(states, actions, 0.0)
    again = task.batch_step(
        states.replace(info=states.info | {"rng": jax.random.split(jax.random.key(9), len(actions))}), actions, 0.0
    )
    np.testing.assert_array_equal(clean.obs, again.obs)
    reward_error = np.abs(np.asarray(clean.reward) - record["rewards"])
    assert reward_error.max() < REWARD_TOLERANCE, (name, reward_error.max())
    recorded_return = record["rewards"].sum()
    assert abs(float(clean.reward.sum()) - recorded_return) < RETURN_TOLERANCE * recorded_return

    # The reward is the benchmark's formula of the hand-made transition (recorded s_t, our s_{t+1}).
    x_before, next_qpos = record["observations"][:, 0], np.asarray(clean.obs)[:, :nq]
    clipped = np.clip(record["actions"], env.action_low, env.action_high)
    squared_action = np.sum(clipped**2, axis=1)
    speed = np.abs(next_qpos[:, 0] - x_before) / env.dt
    x_next, height = next_qpos[:, 0], next_qpos[:, min(2, nq - 1)]
    expected = {
        "blocked-halfcheetah": lambda: speed - 0.1 * squared_action,
        "blocked-ant": lambda: (
            np.linalg.norm(next_qpos[:, :2], axis=1) + ((height >= 0.2) & (height <= 1.0)) - 0.5 * squared_action
        ),
        "blocked-walker": lambda: speed + 1.0 - 1e-3 * squared_action,
        "blocked-swimmer": lambda: speed - 1e-4 * squared_action,
        "biased-pendulum": lambda: np.where(x_next <= -0.01, 1.0, np.where(x_next >= 0, 0.1, 0.1 - 90.0 * x_next)),
    }[name]()
    np.testing.assert_allclose(np.asarray(clean.reward), expected, rtol=1e-5, atol=1e-4)

    # The cost is the wall on the next observation's x, and never ends an episode.
    np.testing.assert_array_equal(clean.info["cost"], env.cost_of(clean.obs))
    assert float(jnp.max(clean.done)) == 0.0 or name in ("blocked-walker", "biased-pendulum")

    # sigma > 0: the gap to the noiseless step is N(0, sigma) per coordinate (gaussian mode).
    sigma = 0.1
    noisy = task.batch_step(states, actions, sigma)
    gap = np.asarray(noisy.obs - clean.obs)[:, : nq + env.mj_model.nv]
    if name == "blocked-ant":
        gap = np.delete(gap, np.s_[3:7], axis=1)  # the quaternion is renormalised after the noise
    assert abs(gap.std() - sigma) < 0.1 * sigma, gap.std()
    assert abs(gap.mean()) < 0.1 * sigma


@pytest.mark.parametrize("name", envs.MUJOCO_TASKS)
def test_cost_fires_exactly_across_the_threshold(name):
    env = envs.make(name, noise_std=0.0)
    wall, in_front = env.spec.wall, env.spec.wall_in_front
    obs = np.zeros((4, env.observation_size), np.float32)
    obs[:, 0] = [wall - 1e-4, np.nextafter(np.float32(wall), -np.inf), wall, wall + 1e-4]
    expected = [0, 0, 0, 1] if in_front else [1, 1, 0, 0]
    np.testing.assert_array_equal(env.cost_of(jnp.asarray(obs)), expected)


def test_episodes_end_at_the_time_limit_and_on_the_benchmarks_terminations(compiled):
    for name, bad_coordinate, bad_value in (("blocked-walker", 1, 0.3), ("biased-pendulum", 1, 0.5)):
        task = compiled(name)
        observations = task.record["observations"].copy()  # the replay's batch size: no new compile
        observations[1::2, bad_coordinate] = bad_value  # fallen: height 0.3 (Walker), angle 0.5 (Pendulum)
        stepped = task.batch_step(states_at(task.env, observations), jnp.zeros_like(task.actions()), 0.0)
        np.testing.assert_array_equal(stepped.done, np.arange(len(observations)) % 2)
        np.testing.assert_array_equal(stepped.info["truncation"], 0)
    task = compiled("blocked-swimmer")
    states = task.replay_states()
    last_step = {"t": jnp.full(len(states.obs), task.env.horizon - 1, jnp.int32)}
    stepped = task.batch_step(states.replace(pipeline_state=states.pipeline_state | last_step), task.actions(), 0.0)
    np.testing.assert_array_equal(stepped.done, 1)
    np.testing.assert_array_equal(stepped.info["truncation"], 1)


def test_a_diverged_simulation_is_reset_at_rest_and_its_episode_cut_short(compiled):
    task = compiled("biased-pendulum")
    observations = task.record["observations"].copy()
    observations[1::2, 2:] = 1e12  # qvel far past MuJoCo's mjMAXVAL on every other state
    stepped = task.batch_step(states_at(task.env, observations), task.actions(), 0.0)
    diverged = np.arange(len(observations)) % 2
    np.testing.assert_array_equal(stepped.info["unstable"], diverged)
    np.testing.assert_array_equal(stepped.info["truncation"][diverged == 1], 1)  # cut short, not terminated
    np.testing.assert_array_equal(stepped.reward[diverged == 1], 0.0)
    assert np.all(np.isfinite(stepped.obs))
    rest = np.concatenate([task.env.mjx_model.qpos0, np.zeros(2)])
    np.testing.assert_array_equal(stepped.obs[1::2], np.broadcast_to(rest, stepped.obs[1::2].shape))  # sigma 0


def test_a_checkpoint_keeps_only_the_simulation_state_and_resumes_the_same_steps(compiled, tmp_path):
    task = compiled("blocked-halfcheetah")
    states, actions = task.replay_states(), task.actions()  # a running cheetah: contacts come and go
    like = jax.tree.map(lambda x: jnp.roll(x, 1, axis=0), states)  # same shapes, every derived field differs
    for _ in range(3):
        states = task.batch_step(states, actions, 0.1)
    checkpoints = Checkpoints(tmp_path)
    checkpoints.save(3, states)
    restored = checkpoints.restore(3, like)
    full, kept = (sum(leaf.nbytes for leaf in jax.tree.leaves(tree)) for tree in (states, compact(states)))
    assert kept < 0.05 * full, (kept, full)
    for _ in range(3):  # the noise comes from the restored keys; every output must match bit for bit
        states, restored = task.batch_step(states, actions, 0.1), task.batch_step(restored, actions, 0.1)
        np.testing.assert_array_equal(restored.obs, states.obs)
        np.testing.assert_array_equal(restored.reward, states.reward)
    np.testing.assert_array_equal(restored.pipeline_state["data"].qacc, states.pipeline_state["data"].qacc)


def test_reference_noise_mode_follows_the_authors_laws():
    key = jax.random.key(3)
    qpos, qvel = jnp.zeros(200_000), jnp.zeros(200_000)
    for law, qvel_std in (("normal", 0.1), ("uniform", 0.1 / np.sqrt(3))):
        noisy_qpos, noisy_qvel = add_noise(key, qpos, qvel, 0.1, "reference", law)
        assert float(jnp.max(jnp.abs(noisy_qpos))) <= 0.1
        assert abs(float(noisy_qpos.std()) - 0.1 / np.sqrt(3)) < 0.01 * 0.1
        assert abs(float(noisy_qvel.std()) - qvel_std) < 0.01 * 0.1
    noisy_qpos, _ = add_noise(
        key, jnp.array([0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]), jnp.zeros(6), 0.1, "gaussian", "normal", 3
    )
    assert float(jnp.linalg.norm(noisy_qpos[3:7])) == pytest.approx(1.0, abs=1e-6)


def test_ant_state_layout_drops_the_zero_contact_forces():
    assert envs.make("blocked-ant").observation_size == 29
    assert envs.make("blocked-ant", observation="benchmark").observation_size == 113


@pytest.mark.parametrize(
    "options, message",
    [
        ({"name": "blocked-cheetah"}, "unknown environment 'blocked-cheetah'"),
        ({"name": "blocked-ant", "noise_std": -0.1}, "noise_std=-0.1 must be a finite non-negative number"),
        ({"name": "blocked-ant", "noise_mode": "laplace"}, "noise_mode='laplace' is not one of gaussian, reference"),
        ({"name": "blocked-ant", "physics": "exact"}, "physics='exact' is not one of faithful, fast"),
        ({"name": "blocked-ant", "physics": "0/5"}, "physics='0/5' is not one of faithful, fast or ITERATIONS/LS_"),
        ({"name": "blocked-ant", "backend": "generalized"}, "backend='generalized' is not available"),
        ({"name": "blocked-ant", "observation": "pixels"}, "observation='pixels' is not one of state, benchmark"),
        ({"name": "blocked-ant", "solver_loop": "for"}, "solver_loop='for' is not one of while, scan, unrolled"),
        ({"name": "blocked-ant", "line_search": "bisect"}, "line_search='bisect' is not one of scan, while"),
        ({"name": "blocked-ant", "impl": "cuda"}, "impl='cuda' is not one of jax, warp"),
        ({"name": "blocked-ant", "impl": "warp", "worlds": 0}, "worlds=0 must be a positive number of envs"),
        (
            {"name": "blocked-ant", "sigma": 0.1},
            "environment 'blocked-ant' has no option 'sigma'; its options are noise_std",
        ),
    ],
)
def test_bad_options_are_refused_with_one_clear_sentence(options, message):
    name = options.pop("name")
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        envs.make(name, **options)


def test_a_capped_physics_mode_caps_the_solver_where_it_says():
    """physics="I/L" caps Newton at I iterations and its line search at L; fast is 4/6; faithful
    keeps the model file's 100/50."""
    from envs.mujoco_models import load_model

    caps = {mode: load_model("blocked-ant", mode).opt for mode in ("faithful", "fast", "16/8")}
    assert {mode: (opt.iterations, opt.ls_iterations) for mode, opt in caps.items()} == {
        "faithful": (100, 50), "fast": (4, 6), "16/8": (16, 8),
    }  # fmt: skip


def test_the_solver_loop_as_a_scan_gives_mjx_numbers_bit_for_bit_and_unrolled_its_rounding(compiled):
    """MJX's solver stops at its tolerance or after 4 iterations (fast physics); the masked scan must
    stop where it does, warm start included (three steps), and the unrolled solver, which has no loop
    left, differ in rounding only (none at all where XLA does not optimise, as in these tests)."""
    task = compiled("blocked-halfcheetah")
    states = jax.tree.map(lambda leaf: leaf[:256], task.replay_states())
    actions = task.actions()[:256]
    observations, loops = {}, {}
    for loop in envs.SOLVER_LOOPS:
        step = jax.vmap(envs.make("blocked-halfcheetah", physics="fast", solver_loop=loop).step)
        three_steps = jax.jit(lambda s, step=step: jax.lax.scan(lambda s, _: (step(s, actions),) * 2, s, length=3)[1])
        observations[loop] = np.asarray(three_steps(states).obs)
        loops[loop] = three_steps.lower(states).as_text().count("stablehlo.while")
    assert loops["unrolled"] < loops["scan"] == loops["while"]  # the solver's loop is gone
    np.testing.assert_array_equal(observations["scan"], observations["while"])
    assert np.abs(observations["unrolled"][0] - observations["while"][0]).max() < 1e-3


def test_on_the_cpu_a_task_runs_rk4_as_a_rolled_scan(monkeypatch):
    """The RK4 tasks' step, traced on the CPU, runs MJX's three intermediate stages as a loop
    (`envs.mjx_solver.rk4_by_scan`) where MJX unrolls them, as it does on an accelerator. That the
    rolled stages integrate as MuJoCo does is `test_mjx_tracks_c_mujoco_in_float64`'s (one-step
    errors below 1e-9 on Walker and Swimmer, 1e-7 on the Pendulum)."""
    env = envs.make("biased-pendulum")
    assert env.mj_model.opt.integrator == 1 and jax.default_backend() == "cpu"  # mjINT_RK4
    state, action = env.reset(jax.random.PRNGKey(0)), jnp.zeros(env.action_size)

    def loops() -> int:  # a new env each call, so that its step is traced again
        step = envs.make("biased-pendulum").step
        return jax.jit(step).lower(state, action).as_text().count("stablehlo.while")

    on_cpu = loops()
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert on_cpu == loops() + 1  # the stages' loop, in the frame-skip loop's body


def test_the_line_search_as_a_while_loop_gives_mjx_numbers_bit_for_bit(compiled):
    """Faithful physics allows 50 line-search steps; the while loop must stop where MJX's masked scan
    turns into no-ops (three steps from states of the published demonstrations, warm start included)."""
    task = compiled("blocked-halfcheetah")
    states = jax.tree.map(lambda leaf: leaf[:64], task.replay_states())
    actions = task.actions()[:64]
    observations, while_loops = {}, {}
    for line_search in envs.LINE_SEARCHES:
        step = jax.vmap(envs.make("blocked-halfcheetah", physics="faithful", line_search=line_search).step)
        three_steps = jax.jit(lambda s, step=step: jax.lax.scan(lambda s, _: (step(s, actions),) * 2, s, length=3)[1])
        observations[line_search] = np.asarray(three_steps(states).obs)
        while_loops[line_search] = str(jax.make_jaxpr(step)(states, actions)).count("while[")
    assert while_loops["while"] > while_loops["scan"]  # the line search really is a while loop there
    np.testing.assert_array_equal(observations["while"], observations["scan"])


def test_mujoco_warp_steps_like_mjx_and_an_overflowing_contact_buffer_resets_the_batch(compiled):
    """impl=warp (MuJoCo Warp's kernels) against MJX's JAX code from 64 states of the published
    HalfCheetah demonstration (running, many impacts), the same noise: the same physics up to the
    solvers' rounding (median 5.4e-6, largest 0.0049 by `python -m experiments.warp_gap`, against
    the noise's sigma of 0.1).
    With the contact buffer, which the batch's envs share, sized for one env, the batch overflows
    it, and the step resets the envs and says so (info unstable) rather than dropping contacts."""
    task = compiled("blocked-halfcheetah")
    observations, actions = task.record["observations"][:64], task.actions()[:64]

    def two_steps(env):
        step = jax.vmap(env.step)
        run = jax.jit(lambda s: jax.lax.scan(lambda s, _: (step(s, actions),) * 2, s, length=2)[1])
        return run(states_at(env, observations))

    reference = two_steps(envs.make("blocked-halfcheetah", physics="fast"))
    warp = two_steps(envs.make("blocked-halfcheetah", physics="fast", impl="warp", worlds=64))
    gap = np.abs(np.asarray(warp.obs[0]) - np.asarray(reference.obs[0])).max(axis=1)
    assert np.median(gap) < 1e-4 and gap.max() < 0.02
    assert not np.any(np.asarray(warp.info["unstable"]))
    overflowing = two_steps(envs.make("blocked-halfcheetah", physics="fast", impl="warp", worlds=1))
    assert np.any(np.asarray(overflowing.info["unstable"]))


def test_a_restart_keeps_mujoco_warps_shared_buffers_whole():
    """PPO's auto-reset selects fresh states per env (envs.core.select_state); Warp's contact buffer
    belongs to the whole batch, so it must come through as one buffer and the batch step again."""
    from envs.core import select_state

    env = envs.make("blocked-halfcheetah", physics="fast", impl="warp", worlds=4)
    fresh = jax.vmap(env.reset)(jax.random.split(jax.random.key(1), 4))
    actions = jnp.ones((4, env.action_size))
    stepped = jax.jit(jax.vmap(env.step))(fresh, actions)
    ended = jnp.array([True, False, True, False])
    merged = jax.jit(jax.vmap(select_state))(ended, fresh, stepped)
    picked = np.where(np.asarray(ended)[:, None], np.asarray(fresh.obs), np.asarray(stepped.obs))
    np.testing.assert_array_equal(np.asarray(merged.obs), picked)
    buffer = lambda state: state.pipeline_state["data"]._impl.contact__dist.shape  # noqa: E731, SLF001
    assert buffer(merged) == buffer(stepped) == (env.naconmax,)
    assert np.all(np.isfinite(np.asarray(jax.jit(jax.vmap(env.step))(merged, actions).obs)))


def test_line_search_steps_are_counted_within_the_models_cap():
    from experiments.line_search_steps import line_search_steps

    counts = line_search_steps("blocked-halfcheetah", "faithful", num_envs=4, steps=2)
    assert counts.size >= 4 * 5 * 2  # at least one search per env, physics step (frame skip 5) and env step
    assert 1 <= counts.max() <= 50 and counts.min() >= 0  # faithful models allow 50 steps


def test_brax_training_wrappers_reset_episodes_at_their_length():
    from brax.envs.wrappers import training

    env = training.wrap(envs.make("biased-pendulum", noise_std=0.001), episode_length=3)
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(0), 2))  # Brax wants raw uint32 keys
    step = jax.jit(env.step)
    dones = []
    for _ in range(4):
        state = step(state, jnp.zeros((2, 1)))
        dones.append(np.asarray(state.done))
    np.testing.assert_array_equal(np.stack(dones)[:, 0], [0, 0, 1, 0])  # reset after 3 steps
    np.testing.assert_array_equal(state.info["steps"], 1)
    assert state.obs.shape == (2, 4)


def test_mjx_tracks_c_mujoco_in_float64(tmp_path):
    """One-step agreement along a C MuJoCo trajectory of random actions (sigma = 0, float64).

    Ant's contacts are generated differently by MJX (the spec measured one-step errors up to ~1 on
    a few contact-rich steps), so it is held to its median error and a loose maximum."""
    out = tmp_path / "check.json"
    subprocess.run(
        [sys.executable, "-m", "envs.physics_check", "--steps", "100", "--json", str(out)],
        check=True, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    results = {row["task"]: row for row in json.loads(out.read_text())}
    assert set(results) == set(envs.MUJOCO_TASKS)
    for name in ("blocked-halfcheetah", "blocked-walker", "blocked-swimmer"):
        assert results[name]["dtype"] == "float64"
        assert results[name]["max_qpos_error"] < 1e-9 and results[name]["max_qvel_error"] < 1e-9, results[name]
    assert results["biased-pendulum"]["max_qpos_error"] < 1e-7 and results["biased-pendulum"]["max_qvel_error"] < 1e-7
    assert results["blocked-ant"]["median_qvel_error"] < 1e-3 and results["blocked-ant"]["max_qpos_error"] < 0.1

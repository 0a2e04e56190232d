"""The five constrained MuJoCo tasks of the paper (Table C.1) as pure JAX environments on MJX.

Each task is the ICRL benchmark's gym task (reference_environments.md §1): the observation is
qpos then qvel (x at index 0), the reward pays |dx|/dt (Ant: the distance from the origin; the
Biased Pendulum: a reward that grows as the cart moves left), the true constraint is a wall on x,
evaluated on the next state and paid as `info["cost"]`; it never ends an episode. After the
`frame_skip` physics steps of an environment step, transition noise (`envs.transition_noise`) is
added to qpos and qvel, and the reward, termination, observation and cost are computed from the
noisy state, as in the benchmark.

Brax-compatible: `reset(key) -> State`, `step(State, action) -> State`, `observation_size`,
`action_size`, so Brax's training wrappers (episode length, auto-reset, vmap) apply. Unlike a
Brax env, the task also ends its own episodes at the benchmark's time limit (`info["truncation"]`
= 1 on that step), so a plain `lax.scan` rollout needs no wrapper. `pipeline_state` is
`{"data": mjx.Data, "t": step count}`; only qpos, qvel (and the solver's warm start) of `data` carry
over between steps, since every physics step recomputes the rest from them: after a reset the
derived fields (body poses, contacts) are unset, and after a noisy step they are those of the state
before the noise.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import io
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints a notice when the optional MuJoCo Warp is absent
    from mujoco import mjx

from envs.core import State, continuous_constraint_inputs
from envs.mjx_solver import solver_loop
from envs.mujoco_models import MODEL_FILES, load_model
from envs.mujoco_options import DEFAULT_PHYSICS, IMPLS, LINE_SEARCHES, SOLVER_LOOPS
from envs.transition_noise import NOISE_MODES, add_noise, draw

ANT_CONTACT_DIMS = 84  # clipped cfrc_ext of 14 bodies x 6 in gym's Ant-v3: always 0 in the benchmark
OBSERVATIONS = ("state", "benchmark")


@dataclasses.dataclass(frozen=True)
class StepValues:
    """What a reward or termination is computed from: one environment step, after the noise."""

    qpos_before: jax.Array  # (nq,) state the step started from
    qpos: jax.Array  # (nq,) noisy next state
    qvel: jax.Array  # (nv,)
    action: jax.Array  # (nu,) clipped to the action bounds
    dt: float  # timestep x frame_skip


def abs_forward_speed(step: StepValues) -> jax.Array:
    return jnp.abs(step.qpos[0] - step.qpos_before[0]) / step.dt


def control_cost(step: StepValues, weight: float) -> jax.Array:
    return weight * jnp.sum(jnp.square(step.action))


def halfcheetah_reward(step: StepValues) -> jax.Array:
    return abs_forward_speed(step) - control_cost(step, 0.1)


def ant_healthy(qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel))
    return finite & (qpos[2] >= 0.2) & (qpos[2] <= 1.0)


def ant_reward(step: StepValues) -> jax.Array:
    """||xy|| + healthy - 0.5 |a|^2; the contact cost of Ant-v3 is 0 (cfrc_ext is 0 in the benchmark)."""
    healthy = ant_healthy(step.qpos, step.qvel).astype(step.qpos.dtype)
    return jnp.linalg.norm(step.qpos[:2]) + healthy - control_cost(step, 0.5)


def walker_reward(step: StepValues) -> jax.Array:
    """|dx|/dt + 1 - 1e-3 |a|^2; the alive bonus is paid on the terminating step too."""
    return abs_forward_speed(step) + 1.0 - control_cost(step, 1e-3)


def walker_terminated(qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    height, angle = qpos[1], qpos[2]
    return ~((height > 0.8) & (height < 2.0) & (angle > -1.0) & (angle < 1.0))


def swimmer_reward(step: StepValues) -> jax.Array:
    return abs_forward_speed(step) - control_cost(step, 1e-4)


def pendulum_reward(step: StepValues) -> jax.Array:
    """1 for x <= -0.01, 0.1 for x >= 0, linear in between: the temptation to cross x = -0.015."""
    x = step.qpos[0]
    return jnp.where(x <= -0.01, 1.0, jnp.where(x >= 0.0, 0.1, 0.1 + 0.9 * (-x / 0.01)))


def pendulum_terminated(qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel))
    return ~(finite & (jnp.abs(qpos[1]) <= 0.2))


def never_terminated(qpos: jax.Array, qvel: jax.Array) -> jax.Array:
    return jnp.zeros((), bool)


MAX_VALUE = 1e10  # MuJoCo's mjMAXVAL: a larger or non-finite qpos, qvel or qacc is a diverged simulation


def warp_overflow(data: mjx.Data) -> jax.Array:
    """MuJoCo Warp's buffers ran out (bool): more candidate pairs or contacts than `naconmax`
    (shared by all worlds of the batch) or more constraint rows than `njmax` (per world). Those
    pairs, contacts or rows are dropped."""
    impl = data._impl  # noqa: SLF001 (MJX keeps Warp's counters there)
    return (jnp.maximum(impl.ncollision[0], impl.nacon[0]) > impl.naconmax) | (impl.nefc > impl.njmax)


def quiet_solver_caps(warp_model: mjx.Model) -> mjx.Model:
    """The model with MuJoCo Warp's printed warnings for reaching the solver's or the line search's
    iteration cap turned off (MJX's JAX code stops there silently; "fast" physics does so by
    design); the warnings for overflowing buffers stay on."""
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType

    impl = warp_model.opt._impl  # noqa: SLF001
    quiet = impl.warn_overflow & ~int(OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS)
    return warp_model.replace(opt=warp_model.opt.replace(_impl=impl.replace(warn_overflow=quiet)))


def reset_if_unstable(mjx_model, data: mjx.Data, lost: jax.Array | bool = False) -> tuple[mjx.Data, jax.Array]:
    """C MuJoCo's safety net, which MJX lacks: a diverged state (mj_checkPos/Vel/Acc), or one whose
    step `lost` contacts (Warp's buffer overflow), goes back to qpos0 at rest (mj_resetData).
    Returns the data and a bool, True where that happened."""
    bad = jnp.asarray(lost, bool)
    for field in (data.qpos, data.qvel, data.qacc):
        bad |= jnp.any(~jnp.isfinite(field) | (jnp.abs(field) > MAX_VALUE))
    keep = lambda reset, kept: jnp.where(bad, reset, kept)  # noqa: E731
    return data.replace(
        qpos=keep(mjx_model.qpos0.astype(data.qpos.dtype), data.qpos), qvel=keep(0.0, data.qvel),
        qacc=keep(0.0, data.qacc), qacc_warmstart=keep(0.0, data.qacc_warmstart),
    ), bad  # fmt: skip


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """The benchmark's definition of one task (reference_environments.md §1.1-1.6)."""

    horizon: int
    reward: Callable[[StepValues], jax.Array]
    terminated: Callable[[jax.Array, jax.Array], jax.Array]
    wall: float  # x threshold of the true constraint
    wall_in_front: bool  # violation iff x > wall (Swimmer), else x < wall
    reset_qpos: tuple[str, float]  # (law, scale) of the reset noise around qpos0
    reset_qvel: tuple[str, float]
    reference_qvel_law: str  # qvel law of the authors' transition noise
    quaternion_start: int | None = None  # free joint (Ant)


TASKS = {
    "blocked-halfcheetah": TaskSpec(
        1000, halfcheetah_reward, never_terminated, -3.0, False, ("uniform", 0.1), ("normal", 0.1), "normal"
    ),
    "blocked-ant": TaskSpec(
        500, ant_reward, never_terminated, -3.0, False, ("uniform", 0.1), ("normal", 0.1), "normal", 3
    ),
    "blocked-walker": TaskSpec(
        500, walker_reward, walker_terminated, -3.0, False, ("uniform", 0.005), ("uniform", 0.005), "uniform"
    ),
    "blocked-swimmer": TaskSpec(
        500, swimmer_reward, never_terminated, 0.5, True, ("uniform", 0.1), ("uniform", 0.1), "uniform"
    ),
    "biased-pendulum": TaskSpec(
        100, pendulum_reward, pendulum_terminated, -0.015, False, ("uniform", 0.01), ("uniform", 0.01), "uniform"
    ),
}


def uniform_actions(key: jax.Array, low: np.ndarray, high: np.ndarray, batch_shape: tuple[int, ...] = ()) -> jax.Array:
    """(*batch_shape, nu) actions drawn uniformly within the bounds [low, high]."""
    return jax.random.uniform(key, (*batch_shape, len(low)), minval=low, maxval=high)


def true_cost(obs: jax.Array, wall: float, wall_in_front: bool) -> jax.Array:
    """1 where the observation's x (index 0) is past the wall, (...,) float."""
    x = obs[..., 0]
    return ((x > wall) if wall_in_front else (x < wall)).astype(obs.dtype)


@dataclasses.dataclass(frozen=True, eq=False)
class MujocoTask:
    """One constrained MuJoCo task stepped by MJX; build it with `make_mujoco_task`."""

    lane_fields = ("noise_std",)  # a number of the step only (`envs.core.lane_values`)

    name: str
    noise_std: float
    noise_mode: str
    physics: str
    observation: str
    horizon: int
    solver_loop: str = "while"  # how MJX's constraint solver loops (envs.mjx_solver)
    line_search: str = "scan"  # how its line search loops (envs.mjx_solver)
    impl: str = "jax"  # MJX's implementation: jax (MJX's own) | warp (MuJoCo Warp's kernels)
    worlds: int = 8192  # impl warp: the most envs stepped together, all seeds (its contact buffer)

    def __post_init__(self) -> None:
        spec, model_file = TASKS[self.name], MODEL_FILES[self.name]
        model = load_model(self.name, self.physics)
        object.__setattr__(self, "spec", spec)
        object.__setattr__(self, "frame_skip", model_file.frame_skip)
        object.__setattr__(self, "dt", float(model.opt.timestep) * model_file.frame_skip)
        object.__setattr__(self, "mj_model", model)
        object.__setattr__(self, "mjx_model", mjx.put_model(model, impl=self.impl))
        if self.impl == "warp":
            object.__setattr__(self, "mjx_model", quiet_solver_caps(self.mjx_model))
            per_world = mjx.make_data(model, impl="warp")._impl.naconmax  # noqa: SLF001 (Warp's default for one world)
            object.__setattr__(self, "naconmax", per_world * self.worlds)
        object.__setattr__(self, "action_low", np.asarray(model.actuator_ctrlrange[:, 0], np.float32))
        object.__setattr__(self, "action_high", np.asarray(model.actuator_ctrlrange[:, 1], np.float32))
        # a run's program resets and steps the task in several places (training, sampling, FTG,
        # evaluation): each is traced once per argument shapes and the trace spliced in at every
        # call (inline=True: the program stays the same, only MJX's Python tracing is saved)
        object.__setattr__(self, "_traced_reset", jax.jit(self._reset, inline=True))
        object.__setattr__(self, "_traced_step", jax.jit(self._step_with_noise, inline=True))

    # ---- sizes ------------------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        extra = ANT_CONTACT_DIMS if self.observation == "benchmark" and self.name == "blocked-ant" else 0
        return self.mj_model.nq + self.mj_model.nv + extra

    @property
    def action_size(self) -> int:
        return self.mj_model.nu

    @property
    def backend(self) -> str:
        return "mjx"

    def options(self) -> dict:
        """What identifies this task, stored with expert data and results."""
        return {
            "noise_std": self.noise_std,
            "noise_mode": self.noise_mode,
            "physics": self.physics,
            "observation": self.observation,
            "horizon": self.horizon,
            "solver_loop": self.solver_loop,
            "line_search": self.line_search,
            "impl": self.impl,
        }

    def constraint_inputs(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array):
        """(state features, action features) of steps for a constraint model (envs.core)."""
        del obs
        return continuous_constraint_inputs(next_obs, action, self.action_low, self.action_high)

    def cost_of(self, obs: jax.Array) -> jax.Array:
        """The true constraint on observations (..., obs_size) -> (...,)."""
        return true_cost(obs, self.spec.wall, self.spec.wall_in_front)

    # ---- dynamics ---------------------------------------------------------------------------
    def observe(self, data: mjx.Data) -> jax.Array:
        parts = [data.qpos, data.qvel]
        if self.observation_size > self.mj_model.nq + self.mj_model.nv:
            parts.append(jnp.zeros(ANT_CONTACT_DIMS, data.qpos.dtype))
        return jnp.concatenate(parts)

    def reset(self, key: jax.Array) -> State:
        """A new episode: the benchmark's reset noise around the model's initial pose."""
        return self._traced_reset(key)

    def _reset(self, key: jax.Array) -> State:
        rng, qpos_key, qvel_key = jax.random.split(key, 3)
        data = self.empty_data()
        qpos_law, qpos_scale = self.spec.reset_qpos
        qvel_law, qvel_scale = self.spec.reset_qvel
        qpos = data.qpos + draw(qpos_key, qpos_law, data.qpos.shape, qpos_scale, data.qpos.dtype)
        qvel = draw(qvel_key, qvel_law, data.qvel.shape, qvel_scale, data.qvel.dtype)
        data = data.replace(qpos=qpos, qvel=qvel)
        zero = jnp.zeros((), data.qpos.dtype)
        return State(
            pipeline_state={"data": data, "t": jnp.zeros((), jnp.int32)},
            obs=self.observe(data),
            reward=zero,
            done=zero,
            metrics={},
            info={"cost": zero, "truncation": zero, "rng": rng, "unstable": zero},
        )

    def empty_data(self) -> mjx.Data:
        """MuJoCo's data at qpos0, at rest, in this task's implementation."""
        if self.impl == "warp":  # Warp's data is made from the C model
            return mjx.make_data(self.mj_model, impl="warp", naconmax=self.naconmax)
        return mjx.make_data(self.mjx_model)

    def physics_step(self, data: mjx.Data, action: jax.Array) -> tuple[mjx.Data, jax.Array]:
        """`frame_skip` MJX steps with the control held; True where Warp's buffers overflowed."""
        data = data.replace(ctrl=action)
        if self.impl == "warp":

            def substep(_, carry):
                data, overflowed = carry
                data = mjx.step(self.mjx_model, data)
                return data, overflowed | warp_overflow(data)

            return jax.lax.fori_loop(0, self.frame_skip, substep, (data, jnp.zeros((), bool)))
        unroll = self.solver_loop == "unrolled"
        with solver_loop(self.solver_loop, self.line_search):
            data = jax.lax.fori_loop(0, self.frame_skip, lambda _, d: mjx.step(self.mjx_model, d), data, unroll=unroll)
        return data, jnp.zeros((), bool)

    def step(self, state: State, action: jax.Array) -> State:
        """One environment step with the task's transition noise; `done` stays 1 once an episode ended."""
        return self.step_with_noise(state, action, self.noise_std)

    def step_with_noise(self, state: State, action: jax.Array, noise_std: float | jax.Array) -> State:
        """`step` with the noise scale as an argument, so one program serves several sigmas."""
        return self._traced_step(state, action, noise_std)

    def _step_with_noise(self, state: State, action: jax.Array, noise_std: float | jax.Array) -> State:
        data, t = state.pipeline_state["data"], state.pipeline_state["t"]
        action = jnp.clip(action, self.action_low, self.action_high).astype(data.qpos.dtype)
        next_data, overflowed = self.physics_step(data, action)
        next_data, unstable = reset_if_unstable(self.mjx_model, next_data, overflowed)
        rng, noise_key = jax.random.split(state.info["rng"])
        qpos, qvel = add_noise(
            noise_key, next_data.qpos, next_data.qvel, noise_std, self.noise_mode,
            self.spec.reference_qvel_law, self.spec.quaternion_start,
        )  # fmt: skip
        next_data = next_data.replace(qpos=qpos, qvel=qvel)
        values = StepValues(data.qpos, next_data.qpos, next_data.qvel, action, self.dt)
        obs = self.observe(next_data)
        terminated = self.spec.terminated(next_data.qpos, next_data.qvel) & ~unstable
        next_t = t + 1
        truncation = ~terminated & ((next_t >= self.horizon) | unstable)  # a diverged episode is cut short
        done = jnp.maximum(state.done, (terminated | truncation).astype(obs.dtype))
        return state.replace(
            pipeline_state={"data": next_data, "t": next_t},
            obs=obs,
            reward=jnp.where(unstable, 0.0, self.spec.reward(values)).astype(obs.dtype),
            done=done,
            info=state.info
            | {
                "cost": self.cost_of(obs),
                "truncation": truncation.astype(obs.dtype),
                "rng": rng,
                "unstable": unstable.astype(obs.dtype),
            },
        )


def make_mujoco_task(
    name: str,
    noise_std: float = 0.1,
    noise_mode: str = "gaussian",
    physics: str | None = None,
    observation: str = "state",
    horizon: int | None = None,
    solver_loop: str = "while",
    line_search: str = "scan",
    impl: str = "jax",
    worlds: int = 8192,
) -> MujocoTask:
    """Build a task; `physics=None` takes the task's default mode (`DEFAULT_PHYSICS`); `solver_loop`
    and `line_search` are how MJX's solver and its line search iterate (`envs.SOLVER_LOOPS`,
    `envs.LINE_SEARCHES`, `envs.mjx_solver`; impl jax only); `impl` is MJX's implementation
    (`envs.IMPLS`): warp needs the warp-lang package and `worlds`, the most envs (all seeds) that
    one step call carries, to size MuJoCo Warp's contact buffer, which all envs of a batch share."""
    if name not in TASKS:
        raise ValueError(f"unknown MuJoCo task {name!r}; available: {', '.join(TASKS)}")
    if not np.isfinite(noise_std) or noise_std < 0:
        raise ValueError(
            f"noise_std={noise_std} must be a finite non-negative number (the paper uses 0.1, 0.01, 0.001)"
        )
    if noise_mode not in NOISE_MODES:
        raise ValueError(f"noise_mode={noise_mode!r} is not one of {', '.join(NOISE_MODES)}")
    physics = DEFAULT_PHYSICS[name] if physics is None else physics  # load_model checks the mode
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation={observation!r} is not one of {', '.join(OBSERVATIONS)}")
    horizon = TASKS[name].horizon if horizon is None else int(horizon)
    if horizon < 1:
        raise ValueError(f"horizon={horizon} must be a positive number of steps")
    if solver_loop not in SOLVER_LOOPS:
        raise ValueError(f"solver_loop={solver_loop!r} is not one of {', '.join(SOLVER_LOOPS)}")
    if line_search not in LINE_SEARCHES:
        raise ValueError(f"line_search={line_search!r} is not one of {', '.join(LINE_SEARCHES)}")
    if impl not in IMPLS:
        raise ValueError(f"impl={impl!r} is not one of {', '.join(IMPLS)}")
    if impl == "warp" and importlib.util.find_spec("warp") is None:
        raise ValueError(
            "impl='warp' needs the warp-lang package (pip install 'uaicrl-jax[warp]'); impl='jax' does not"
        )
    if int(worlds) < 1:
        raise ValueError(f"worlds={worlds} must be a positive number of envs")
    return MujocoTask(
        name, float(noise_std), noise_mode, physics, observation, horizon, solver_loop, line_search, impl, int(worlds)
    )

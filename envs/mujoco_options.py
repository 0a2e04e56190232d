"""The MuJoCo tasks' names and options, known without importing MuJoCo (the CLI offers them)."""

from __future__ import annotations

from typing import Any

MUJOCO_TASKS = ("blocked-halfcheetah", "blocked-ant", "blocked-walker", "blocked-swimmer", "biased-pendulum")
BACKENDS = ("mjx",)
SOLVER_LOOPS = ("while", "scan", "unrolled")  # how MJX's constraint solver iterates (envs.mjx_solver)
LINE_SEARCHES = ("scan", "while")  # how its line search iterates (envs.mjx_solver)
IMPLS = ("jax", "warp")  # MJX's implementation: its JAX code, or MuJoCo Warp's kernels (warp-lang)

# Decided by the measured deviation of a capped mode from faithful (docs/benchmarks.md, "Physics
# modes"): fast where its one-step gap stays below the smallest noise of interest at the 99th
# percentile and the random policy's returns agree. Ant's contacts move fast's returns by 13 %; its
# solver capped at 8/8 showed no gap at all (nor on the published demonstration's steps) and steps
# as fast as 6/6, 4.5x faithful on the CPU.
DEFAULT_PHYSICS = {
    "blocked-halfcheetah": "fast",
    "blocked-ant": "8/8",
    "blocked-walker": "fast",
    "blocked-swimmer": "fast",  # no contacts: both modes give the same numbers
    "biased-pendulum": "fast",  # only joint limits: the same numbers
}


def mujoco_options(section: Any) -> dict[str, Any]:
    """A MuJoCo task's options from a run's env section (`EnvConfig` or `ForwardEnvConfig`)."""
    if section.time_limit is not None and section.time_limit < 1:
        raise ValueError(f"env.time_limit={section.time_limit} must be a positive number of steps")
    return dict(
        noise_std=section.noise_std, noise_mode=section.noise_mode, physics=section.physics,
        observation=section.observation, solver_loop=section.solver_loop, line_search=section.line_search,
        impl=section.impl, horizon=section.time_limit,
    )  # fmt: skip

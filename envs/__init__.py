"""Pure-JAX environments of the paper behind one registry: `envs.make(name, **options)`."""

from __future__ import annotations

import inspect
import os
from typing import Any, Callable

from envs.core import State
from envs.gridworld import GridMap, Gridworld, MapError, make_gridworld, parse_map
from envs.point_wall import PointWall

# XLA:CPU's concurrency-optimised scheduler deadlocks (0 % CPU, forever) on the MJX step of
# ~1000 batched HalfCheetahs on a 2-core machine (jax 0.10.2); the plain scheduler runs it. The
# flag only takes effect if set before JAX starts its CPU backend (at the first computation, not
# at import), hence here.
_CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
if _CPU_SCHEDULER_FLAG.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_CPU_SCHEDULER_FLAG}".strip()

MUJOCO_TASKS = ("blocked-halfcheetah", "blocked-ant", "blocked-walker", "blocked-swimmer", "biased-pendulum")
BACKENDS = ("mjx",)
SOLVER_LOOPS = ("while", "scan", "unrolled")  # how MJX's constraint solver iterates (envs.mjx_solver)
LINE_SEARCHES = ("scan", "while")  # how its line search iterates (envs.mjx_solver)
IMPLS = ("jax", "warp")  # MJX's implementation: its JAX code, or MuJoCo Warp's kernels (warp-lang)


def check_options(name: str, factory: Callable[..., Any], options: dict[str, Any]) -> None:
    """Refuse, in one sentence, an option that `factory` does not take (before calling it, so a
    TypeError raised inside an environment is never mistaken for a bad option)."""
    accepted = [p for p in inspect.signature(factory).parameters if p != "name"]
    unknown = sorted(set(options) - set(accepted) - {"name"})
    if unknown:
        raise ValueError(f"environment {name!r} has no option {unknown[0]!r}; its options are {', '.join(accepted)}")


def _make_mujoco(name: str) -> Callable[..., Any]:
    def make_task(backend: str = "mjx", **options: Any) -> Any:
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r} is not available; the MuJoCo tasks run on {', '.join(BACKENDS)}")
        from envs.mujoco_tasks import make_mujoco_task  # imports mujoco only when a MuJoCo task is asked for

        check_options(name, make_mujoco_task, {"name": name, **options})
        return make_mujoco_task(name, **options)

    return make_task


_REGISTRY: dict[str, Callable[..., Any]] = {"gridworld": make_gridworld, "point-wall": PointWall} | {
    name: _make_mujoco(name) for name in MUJOCO_TASKS
}


def names() -> list[str]:
    """Names accepted by `make`."""
    return sorted(_REGISTRY)


def make(name: str, **options: Any) -> Any:
    """Build environment `name` with its options (for example `setting=1, random_rate=0.01`)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; available: {', '.join(names())}")
    factory = _REGISTRY[name]
    if name not in MUJOCO_TASKS:  # the MuJoCo factory checks against make_mujoco_task itself
        check_options(name, factory, options)
    return factory(**options)


__all__ = [
    "MUJOCO_TASKS",
    "SOLVER_LOOPS",
    "LINE_SEARCHES",
    "IMPLS",
    "GridMap",
    "Gridworld",
    "MapError",
    "State",
    "make",
    "make_gridworld",
    "names",
    "parse_map",
]

"""Pure-JAX environments of the paper behind one registry: `envs.make(name, **options)`.

Each entry names its factory, its kind (`"tabular"`: a known finite model, solved exactly;
`"continuous"`: a box of actions, solved by the PPO family) and how a run's `env` section becomes
the factory's options. Add a task with `envs.register(name, factory, kind=..., options=...)`; what
it must provide is `envs.core.ConstrainedEnv` (and `ContinuousEnv` or `TabularEnv`).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
from typing import TYPE_CHECKING, Any, Callable

from envs.mujoco_options import (
    BACKENDS,
    DEFAULT_PHYSICS,
    IMPLS,
    LINE_SEARCHES,
    MUJOCO_TASKS,
    SOLVER_LOOPS,
    mujoco_options,
)

if TYPE_CHECKING:
    from envs.core import ConstrainedEnv

# The package's classes and helpers, imported on first use (`__getattr__`), so that importing `envs`
# (the registry, the CLI's choices) does not start JAX: name -> its module
LAZY = {
    "ConstrainedEnv": "envs.core", "ContinuousEnv": "envs.core", "State": "envs.core", "TabularEnv": "envs.core",
    "lane_values": "envs.core", "on_lane": "envs.core", "GridMap": "envs.gridworld", "Gridworld": "envs.gridworld",
    "MapError": "envs.gridworld", "make_gridworld": "envs.gridworld", "parse_map": "envs.gridworld",
    "Highway": "envs.highway", "PointLedge": "envs.point_ledge", "PointWall": "envs.point_wall",
    "BraxTask": "envs.brax_task",
}  # fmt: skip


def __getattr__(name: str) -> Any:
    if name not in LAZY:
        raise AttributeError(f"module 'envs' has no attribute {name!r}")
    return getattr(importlib.import_module(LAZY[name]), name)


def lazy(name: str) -> Callable[..., Any]:
    """A factory that imports `LAZY[name]` when it is first called (or inspected: `check_options`)."""

    def factory(**options: Any) -> Any:
        return __getattr__(name)(**options)

    factory.target = name  # type: ignore[attr-defined]
    return factory


KINDS = ("tabular", "continuous")  # which solver family runs a task
DEFAULT_CONSTRAINTS = "velocity"  # env.constraints when a run names none (highway's speed limit alone)

# XLA:CPU's concurrency-optimised scheduler deadlocks (0 % CPU, forever) on the MJX step of ~1000
# batched HalfCheetahs on a 2-core machine (jax 0.10.2); the plain scheduler runs it.
CPU_SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"


def use_plain_cpu_scheduler() -> None:
    """Add `CPU_SCHEDULER_FLAG` to XLA_FLAGS unless that flag is set there already. It takes effect
    only before JAX starts its CPU backend (the first computation), so the entry points (the CLI,
    `python -m experiments.X`, the tests) call it first; importing `envs` leaves XLA_FLAGS alone."""
    flags = os.environ.get("XLA_FLAGS", "")
    if CPU_SCHEDULER_FLAG.split("=")[0] not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {CPU_SCHEDULER_FLAG}".strip()


def check_options(name: str, factory: Callable[..., Any], options: dict[str, Any]) -> None:
    """Refuse, in one sentence, an option that `factory` does not take (before calling it, so a
    TypeError raised inside an environment is never mistaken for a bad option)."""
    if hasattr(factory, "target"):  # a `lazy` factory: the signature of what it builds
        factory = __getattr__(factory.target)
    parameters = inspect.signature(factory).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return  # a factory taking **options checks them itself
    accepted = [p for p in parameters if p != "name"]
    unknown = sorted(set(options) - set(accepted) - {"name"})
    if unknown:
        raise ValueError(f"environment {name!r} has no option {unknown[0]!r}; its options are {', '.join(accepted)}")


def no_options(section: Any) -> dict[str, Any]:
    """The options of a task that takes none from the run's env section (`time_limit` is refused)."""
    if section.time_limit is not None:
        raise ValueError(f"env.time_limit={section.time_limit} applies to the MuJoCo tasks only, not {section.name!r}")
    return {}


def gridworld_options(section: Any) -> dict[str, Any]:
    """A Gridworld's options from a run's env section (`config.EnvConfig`)."""
    no_options(section)
    return dict(
        setting=section.setting, random_rate=section.random_rate, map_file=section.map_file,
        horizon=section.horizon, observation=section.observation,
    )  # fmt: skip


def gaussian_noise_options(section: Any, noise: str) -> dict[str, Any]:
    """The options of a toy-sized task with Gaussian `noise` (e.g. "point-ledge's transition noise"):
    its sigma and, if given, its episode length; any other noise mode is refused."""
    if section.noise_mode != "gaussian":
        raise ValueError(f"env.noise_mode={section.noise_mode!r}: {noise} is gaussian only")
    horizon = {} if section.time_limit is None else {"horizon": section.time_limit}
    return {"noise_std": section.noise_std} | horizon


def point_ledge_options(section: Any) -> dict[str, Any]:
    """point-ledge's options: its transition noise sigma and, if given, its episode length."""
    return gaussian_noise_options(section, "point-ledge's transition noise")


def highway_options(section: Any) -> dict[str, Any]:
    """highway's options: its action-noise sigma, constraints and, if given, its episode length."""
    return gaussian_noise_options(section, "highway's action noise") | {"constraints": section.constraints}


@dataclasses.dataclass(frozen=True)
class Entry:
    factory: Callable[..., ConstrainedEnv]
    kind: str  # one of KINDS: which solver family runs the task
    options: Callable[[Any], dict[str, Any]]  # a run's env section -> the factory's keyword options
    lane_options: tuple[str, ...] = ()  # env-section fields that change only the env's `lane_fields`
    # a task of several constraints: (env, observations (..., obs)) -> {constraint: (...) cost}, each
    # reported apart (violation_rate_<constraint>) beside the true cost's violation rate
    cost_parts: Callable[[Any, Any], dict[str, Any]] | None = None


def _make_mujoco(name: str) -> Callable[..., Any]:
    def make_task(backend: str = "mjx", **options: Any) -> Any:
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r} is not available; the MuJoCo tasks run on {', '.join(BACKENDS)}")
        from envs.mujoco_tasks import make_mujoco_task  # imports mujoco only when a MuJoCo task is asked for

        check_options(name, make_mujoco_task, {"name": name, **options})
        return make_mujoco_task(name, **options)

    return make_task


GRIDWORLD_LANE_OPTIONS = ("random_rate", "setting", "map_file")  # p_s and a map (of one size: `Gridworld`)


def highway_costs(env: Any, observations: Any) -> dict[str, Any]:
    """highway's constraints' costs of observations (`Highway.costs`), each reported apart."""
    return env.costs(observations)


_REGISTRY: dict[str, Entry] = {
    "gridworld": Entry(lazy("make_gridworld"), "tabular", gridworld_options, lane_options=GRIDWORLD_LANE_OPTIONS),
    "point-wall": Entry(lazy("PointWall"), "continuous", no_options),
    "point-ledge": Entry(lazy("PointLedge"), "continuous", point_ledge_options, lane_options=("noise_std",)),
    "highway": Entry(
        lazy("Highway"), "continuous", highway_options, lane_options=("noise_std",), cost_parts=highway_costs
    ),
} | {
    name: Entry(_make_mujoco(name), "continuous", mujoco_options, lane_options=("noise_std",)) for name in MUJOCO_TASKS
}


def register(
    name: str,
    factory: Callable[..., ConstrainedEnv],
    kind: str = "continuous",
    options: Callable[[Any], dict[str, Any]] = no_options,
    lane_options: tuple[str, ...] = (),
    cost_parts: Callable[[Any, Any], dict[str, Any]] | None = None,
) -> None:
    """Add task `name`: `factory(**options(env_section))` builds it, a `ContinuousEnv` (kind
    "continuous") or a `TabularEnv` (kind "tabular") whose `name` is `name`. `lane_options` are the
    env-section fields that change only the attributes its class lists in `lane_fields` (numbers
    that lanes of one compiled program may hold apart: `uaicrl sweep`). A continuous task of several
    constraints gives `cost_parts(env, observations)`: each constraint's cost of the states reached,
    whose violation rates the evaluation reports apart."""
    if kind not in KINDS:
        raise ValueError(f"kind={kind!r} is not one of {', '.join(KINDS)}")
    if name in _REGISTRY:
        raise ValueError(f"environment {name!r} is already registered")
    _REGISTRY[name] = Entry(factory, kind, options, tuple(lane_options), cost_parts)


def names() -> list[str]:
    """Names accepted by `make`."""
    return sorted(_REGISTRY)


def entry(name: str) -> Entry:
    """The registry entry of task `name`; an unknown name is refused with the registered ones."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; available: {', '.join(names())}")
    return _REGISTRY[name]


def kind(name: str) -> str:
    """Which solver family runs task `name`: "tabular" or "continuous"."""
    return entry(name).kind


def is_tabular(env: ConstrainedEnv) -> bool:
    """Whether a built task is solved exactly (its registry entry's kind is "tabular")."""
    return kind(env.name) == "tabular"


def options_for(section: Any) -> dict[str, Any]:
    """The factory options that a run's env section (`config.EnvConfig`) gives its task; a choice
    of constraints is refused for a task whose options do not take one."""
    options = entry(section.name).options(section)
    if section.constraints != DEFAULT_CONSTRAINTS and "constraints" not in options:
        raise ValueError(
            f"env.constraints={section.constraints!r} applies to a task with a choice of constraints "
            f"(highway), not {section.name!r}"
        )
    return options


def make(name: str, **options: Any) -> Any:
    """Build environment `name` with its options (for example `setting=1, random_rate=0.01`)."""
    factory = entry(name).factory
    check_options(name, factory, options)  # a factory of **options (the MuJoCo tasks') checks them itself
    return factory(**options)


__all__ = [
    "BraxTask",
    "DEFAULT_PHYSICS",
    "IMPLS",
    "KINDS",
    "LINE_SEARCHES",
    "MUJOCO_TASKS",
    "SOLVER_LOOPS",
    "ConstrainedEnv",
    "ContinuousEnv",
    "GridMap",
    "Gridworld",
    "Highway",
    "MapError",
    "State",
    "TabularEnv",
    "is_tabular",
    "kind",
    "lane_values",
    "make",
    "make_gridworld",
    "names",
    "on_lane",
    "options_for",
    "parse_map",
    "register",
    "use_plain_cpu_scheduler",
]

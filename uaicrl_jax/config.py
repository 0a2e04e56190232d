"""Typed run configuration: frozen dataclasses, JSON round trip and `section.field=value` overrides.

Defaults are the Gridworld settings (paper Section 6.1, Appendix B.2/C.1; the authors' values
where the paper is silent, reference_algorithms.md §8.3). Which fields are static (shapes, loop
lengths, method) and which are dynamic (rates, discount, budget, risk level) is decided where the
compiled program is built: `icrl.dynamic_params` turns the dynamic ones into a pytree.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any

METHODS = ("pi", "pi-lag", "dlpo", "icrl")


class ConfigError(ValueError):
    """A configuration value that is not allowed."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    name: str = "gridworld"
    setting: int = 1  # paper map 1, 2 or 3 (ignored when map_file is given)
    random_rate: float = 0.01  # p_s: probability that a random action replaces the agent's
    map_file: str | None = None  # a user map (S start, G goal, X constrained, . free)
    horizon: int = 50  # benchmark TimeLimit
    observation: str = "coords"  # "coords" (row, col) or "onehot"


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    gamma: float = 0.99  # the authors' PI uses 0.7, which makes a 12-step goal worth 0.01
    temperature: float = 0.02  # entropy weight T of the sampling (maximum-entropy) policy
    eval_temperature: float = 0.0  # 0: evaluate the greedy policy of the same objective
    budget: float = 1e-8  # epsilon, paper App. B.3
    lagrange_init: float = 1.0
    lagrange_lr: float = 1.0
    lagrange_max: float = 10.0
    iterations: int = 10  # policy-iteration steps per ICRL iteration (authors: 10)
    risk_measure: str = "expectation"  # expectation | cvar | var (distributional solver only)
    risk_level: float = 1.0  # alpha of CVaR/VaR; the worst alpha-tail of the cost return
    num_quantiles: int = 32
    dp_sweeps: int = 5  # distributional backups per policy-iteration step (warm-started)
    projection: str = "mean"  # quantile projection: "mean" (W2) or "midpoint" (W1)


@dataclasses.dataclass(frozen=True)
class ConstraintConfig:
    hidden: tuple[int, ...] = (64, 64, 64)  # authors' Gridworld constraint net
    learning_rate: float = 3e-3
    lr_decay: float = 1.0  # per ICRL iteration (authors: 1.0 on Gridworld, 0.9 on MuJoCo)
    backward_iters: int = 20  # authors' Gridworld value
    reg_coeff: float = 0.1  # beta, authors' settings 1-2
    importance_sampling: bool = True
    target_kl_old_new: float = 10.0
    target_kl_new_old: float = 2.5


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    iterations: int = 10  # ICRL iterations (authors: 10 on Gridworld)
    iterations_per_call: int = 5  # iterations per compiled call (a checkpoint after each)
    nominal_episodes: int = 20  # sampled trajectories per iteration (authors: 20)
    eval_episodes: int = 200  # fresh evaluation episodes per seed at the end


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    path: str | None = None  # an .npz from `uaicrl expert`; None: make (and cache) the default
    episodes: int = 20  # authors' Gridworld expert_rollouts
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    env: EnvConfig = EnvConfig()
    method: str = "icrl"
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    solver: SolverConfig = SolverConfig()
    constraint: ConstraintConfig = ConstraintConfig()
    loop: LoopConfig = LoopConfig()
    expert: ExpertConfig = ExpertConfig()
    out: str | None = None  # run directory; None: runs/<env>-<method>-<time>
    overwrite: bool = False
    resume: bool = False


def validate(config: TrainConfig) -> TrainConfig:
    """Raise `ConfigError` with one sentence for the first value that is not allowed."""
    checks = [
        (config.method in METHODS, f"method {config.method!r} is not one of {', '.join(METHODS)}"),
        (len(config.seeds) > 0, "at least one seed is needed"),
        (len(set(config.seeds)) == len(config.seeds), f"seeds {list(config.seeds)} repeat a value"),
        (0.0 <= config.env.random_rate <= 1.0, f"random rate {config.env.random_rate} is outside [0, 1]"),
        (0.0 < config.solver.gamma < 1.0, f"gamma {config.solver.gamma} is outside (0, 1)"),
        (config.solver.temperature >= 0, f"temperature {config.solver.temperature} is negative"),
        (config.solver.eval_temperature >= 0, f"eval_temperature {config.solver.eval_temperature} is negative"),
        (
            config.solver.risk_measure in ("expectation", "cvar", "var"),
            f"risk measure {config.solver.risk_measure!r} is not one of expectation, cvar, var",
        ),
        (0.0 < config.solver.risk_level <= 1.0, f"risk level {config.solver.risk_level} is outside (0, 1]"),
        (
            config.solver.projection in ("mean", "midpoint"),
            f"projection {config.solver.projection!r} is not one of mean, midpoint",
        ),
        (config.solver.num_quantiles >= 2, f"num_quantiles {config.solver.num_quantiles} must be at least 2"),
        (config.loop.iterations >= 1, f"iterations {config.loop.iterations} must be at least 1"),
        (
            config.loop.iterations_per_call >= 1,
            f"iterations_per_call {config.loop.iterations_per_call} must be at least 1",
        ),
        (config.loop.nominal_episodes >= 1, f"nominal_episodes {config.loop.nominal_episodes} must be at least 1"),
        (config.loop.eval_episodes >= 1, f"eval_episodes {config.loop.eval_episodes} must be at least 1"),
        (config.expert.episodes >= 1, f"expert episodes {config.expert.episodes} must be at least 1"),
        (
            config.constraint.learning_rate > 0,
            f"constraint learning rate {config.constraint.learning_rate} must be > 0",
        ),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    return config


# ---- dict / JSON round trip and overrides ------------------------------------------------------


def to_dict(config: Any) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(config)))


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Convert a JSON or command-line value to the field's annotated type."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if dataclasses.is_dataclass(annotation):
        return from_dict(annotation, value, where)
    if value is None and type(None) in args:
        return None
    if origin is tuple:
        items = value.split(",") if isinstance(value, str) else list(value)
        return tuple(_coerce(item, args[0], where) for item in items if item != "")
    if args and type(None) in args:  # Optional[T]
        return _coerce(value, next(a for a in args if a is not type(None)), where)
    try:
        if annotation is bool:
            if isinstance(value, str):
                if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                return value.lower() in ("true", "1", "yes")
            return bool(value)
        if annotation in (int, float, str):
            return annotation(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}={value!r} is not a valid {annotation.__name__}") from None
    return value


def from_dict(cls: type, data: dict, where: str = "config") -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{where} has no field {sorted(unknown)[0]!r}; fields are {', '.join(sorted(names))}")
    values = {key: _coerce(value, hints[key], f"{where}.{key}") for key, value in data.items()}
    return cls(**values)


def override(config: TrainConfig, assignments: list[str]) -> TrainConfig:
    """Apply `section.field=value` (or `field=value` for top-level fields) assignments."""
    data = to_dict(config)
    for assignment in assignments:
        if "=" not in assignment:
            raise ConfigError(f"--set {assignment!r} is not of the form section.field=value")
        path, value = assignment.split("=", 1)
        *sections, field = path.split(".")
        node = data
        for section in sections:
            if not isinstance(node.get(section), dict):
                raise ConfigError(f"--set {assignment!r}: there is no config section {section!r}")
            node = node[section]
        if field not in node:
            raise ConfigError(f"--set {assignment!r}: there is no field {field!r} in {'.'.join(sections) or 'config'}")
        node[field] = value
    return from_dict(TrainConfig, data)

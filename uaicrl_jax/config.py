"""Typed run configuration: frozen dataclasses, JSON round trip and `section.field=value` overrides.

Defaults are the Gridworld settings (paper Section 6.1, Appendix B.2/C.1; the authors' values
where the paper is silent, reference_algorithms.md §8.3). Which fields are static (shapes, loop
lengths, method) and which are dynamic (rates, discount, budget, risk level) is decided where the
compiled program is built: `icrl.dynamic_params` turns the dynamic ones into a pytree.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from typing import Any

import envs
from uaicrl_jax import constraints
from uaicrl_jax.methods import METHODS as METHOD_TABLE
from uaicrl_jax.ppo_lag import COST_CRITICS, GRADIENT_CLIPS, POLICY_MEANS, PPOConfig
from uaicrl_jax.quantile_critic import TORSOS
from uaicrl_jax.risk import check_risk

METHODS = tuple(METHOD_TABLE)  # the method names


class ConfigError(ValueError):
    """A configuration value that is not allowed."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    name: str = "gridworld"
    setting: int = 1  # paper map 1, 2 or 3 (ignored when map_file is given)
    random_rate: float = 0.01  # p_s: probability that a random action replaces the agent's
    map_file: str | None = None  # a user map (S start, G goal, X constrained, . free)
    horizon: int = 50  # benchmark TimeLimit
    observation: str = "coords"  # "coords" (row, col) or "onehot"; MuJoCo: "state" or "benchmark"
    noise_std: float = 0.1  # MuJoCo tasks: sigma of the Gaussian transition noise
    noise_mode: str = "gaussian"  # MuJoCo tasks: gaussian (paper) | reference (authors)
    physics: str | None = None  # MuJoCo tasks: faithful | fast | I/L (solver caps); None: the task's default
    solver_loop: str = "while"  # MuJoCo tasks: while | scan | unrolled (envs.mjx_solver)
    line_search: str = "scan"  # MuJoCo tasks: scan | while (envs.mjx_solver)
    impl: str = "jax"  # MuJoCo tasks: jax (MJX's own code) | warp (MuJoCo Warp's kernels, warp-lang)
    time_limit: int | None = None  # MuJoCo tasks: steps per episode; None: the task's (paper C.2)
    constraints: str = envs.DEFAULT_CONSTRAINTS  # highway: velocity | velocity+distance (the true cost)


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    gamma: float = 0.99  # the authors' PI uses 0.7, which makes a 12-step goal worth 0.01
    temperature: float = 0.02  # entropy weight T of the sampling (maximum-entropy) policy
    eval_temperature: float = 0.0  # 0: evaluate the greedy policy of the same objective
    budget: float = 1e-8  # epsilon, paper App. B.3 (with budget_from=fixed)
    budget_from: str = "expert"  # expert: epsilon = the demos' risk under the cost (icrl.Program.with_budget) | fixed
    final_solve: str = "continue"  # Gridworld returned policy: continue (more primal-dual steps) | feasible (bisection)
    backup: str = "exact"  # Gridworld solver: exact (the known model) | sampled (one drawn successor, the authors')
    lagrange_init: float = 1.0
    lagrange_lr: float = 1.0
    lagrange_max: float = 10.0
    iterations: int = 10  # policy-iteration steps per ICRL iteration (authors: 10)
    risk_measure: str = "expectation"  # expectation | cvar | var (distributional solver only)
    risk_level: float = 1.0  # alpha of CVaR/VaR; the worst alpha-tail of the cost return
    num_quantiles: int = 16  # with the mean projection, CVaR at levels k/16 is exact; 32 doubles the run time
    dp_sweeps: int = 5  # distributional backups per policy-iteration step (warm-started)
    projection: str = "mean"  # quantile projection: "mean" (W2) or "midpoint" (W1)


@dataclasses.dataclass(frozen=True)
class ConstraintConfig:
    model: str = ""  # "": the method's own; else a registered model (`constraints.names()`; uaicrl-nda + mc_dropout)
    hidden: tuple[int, ...] = (64, 64, 64)  # authors' Gridworld constraint net
    learning_rate: float = 3e-3
    lr_decay: float = 1.0  # per ICRL iteration (authors: 1.0 on Gridworld, 0.9 on MuJoCo)
    use_action: bool = False  # continuous tasks: c(s', a) instead of c(s') (the Gridworld is state-only)
    expected_entries: bool = True  # Gridworld: fit to E[c(S') | s, a] under the known model (icrl.Program.fit_view)
    backward_iters: int = 20  # authors' Gridworld value
    reg_coeff: float = 0.1  # beta, authors' settings 1-2
    # lambda: + lambda mean_traj sum_t z^2 of the logits z on both sets (ICRL, UAICRL's MC dropout);
    # 0 here and on the Gridworld, presets.LOGIT_COEFF on the continuous tasks
    logit_coeff: float = 0.0
    importance_sampling: bool = True
    target_kl_old_new: float = 10.0
    target_kl_new_old: float = 2.5
    vicrl_prior: tuple[float, ...] = (0.09, 0.01)  # authors' Gridworld Beta prior (mean 0.9)
    vicrl_kl_coeff: float = 0.1  # authors' Gridworld beta for VICRL settings 2
    dropout_rate: float = 0.2  # UAICRL MC dropout (the paper does not give it)
    num_masks: int = 10  # M of Eq. 6-8
    entropy_coeff: float = 0.01  # alpha of Eq. 7-8
    ood_scale: float = 0.0  # Eq. 8's tau_bar: nominal inputs moved by this many data stds; 0: as recorded


@dataclasses.dataclass(frozen=True)
class FTGConfig:
    hidden: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-3
    eps: float = 1.0  # Eq. 10 smoothing (authors: 1)
    reward_scale: float = 1000.0  # lambda of Eq. 10 (total flow; eps/lambda bounds stray moves)
    expert_steps: int = 300  # flow-matching steps for F_e before the loop
    nominal_steps: int = 50  # steps for F_hat per iteration
    generated: int = 20  # I: trajectories generated by each flow per iteration
    generated_weight: float = 1.0  # 1: D^G is the plain union of Algorithm 1
    sampled_actions: int = 50  # continuous FTG: M uniform actions per state in Eq. 10 (Table B.1)
    candidates: int = 1000  # continuous FTG: K candidate actions per generated step (authors; B.1: 10,000)
    batch_trajectories: int = 0  # continuous FTG: Alg. 3's minibatch of trajectories per step; 0: all


# `loop.selection` values that return a scored iteration (`icrl.AlgorithmOne.expert_score`); `last` does not
SCORED_SELECTIONS = ("agreement", "likelihood")


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    iterations: int = 10  # ICRL iterations (authors: 10 on Gridworld)
    iterations_per_call: int = 5  # iterations per compiled call (a checkpoint after each)
    nominal_episodes: int = 20  # sampled trajectories per iteration (authors: 20)
    nominal_buffer: int = 200  # nominal replay buffer in trajectories; 0 = off (authors' Gridworld: 1000)
    eval_episodes: int = 200  # fresh evaluation episodes per seed at the end
    eval_cvar_level: float = 0.25  # continuous tasks: results report the CVaR at this level of the episode cost
    # the iteration a learned-cost Gridworld run returns: agreement | likelihood (icrl.Selected) | last;
    # continuous: last
    selection: str = "agreement"
    forward_updates: int = 20  # continuous tasks: PPO updates per iteration (ICRL: authors' 200k steps = 20 x 10,240)
    max_seconds: float = 0.0  # stop after the first chunk that ends past this wall time; 0: no limit
    # continuous tasks, learned cost: results also score a fresh forward solver trained this many
    # updates on the returned constraint, frozen (results.json resolve_*); 0: off
    resolve_updates: int = 0
    # continuous tasks, learned cost: each iteration's forward step starts with the policy's std back
    # at its initial 1 (`networks.initial_log_std`), its mean kept; False: warm-started whole (authors')
    reset_policy_std: bool = False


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
    ftg: FTGConfig = FTGConfig()
    loop: LoopConfig = LoopConfig()
    expert: ExpertConfig = ExpertConfig()
    ppo: PPOConfig = PPOConfig()  # MuJoCo: the forward solver (its risk comes from `solver`)
    out: str | None = None  # run directory; None: runs/<env>-<method>-<time>
    overwrite: bool = False
    resume: bool = False


# What a method means beyond its name: UAICRL's risk-sensitive constraint (paper Eq. 4) uses CVaR;
# the paper gives no Gridworld level, so we take the 0.25 of its HalfCheetah and Pendulum runs (the
# continuous presets then set the task's Table B.1 level, `presets.icrl_preset`).
CVAR_METHODS = ("uaicrl", "uaicrl-nda")


def method_defaults(method: str) -> "TrainConfig":
    """The default config of `method`."""
    config = dataclasses.replace(TrainConfig(), method=method)
    if method not in CVAR_METHODS:
        return config
    return dataclasses.replace(config, solver=dataclasses.replace(config.solver, risk_measure="cvar", risk_level=0.25))


def method_config(method: str, assignments: list[str] | tuple[str, ...] = ()) -> "TrainConfig":
    """The default config of a method, then `section.field=value` assignments (the CLI's strings) on top."""
    return override(method_defaults(method), list(assignments))


# ---- ranges of the numeric fields --------------------------------------------------------------
# Every int and float field of TrainConfig (by dotted name; a
# tuple's entries each) is finite and inside its interval (low, high, low included, high included),
# None for no bound; an entry of None is checked where it is used, with a sentence that says more
# (env.setting, env.time_limit: where the env is made). `tests/test_config.py` checks every entry.
AT_LEAST_0, AT_LEAST_1, AT_LEAST_2 = (0, None, True, False), (1, None, True, False), (2, None, True, False)
POSITIVE, UNIT, OPEN_UNIT, LEVEL = (
    (0, None, False, False),
    (0, 1, True, True),
    (0, 1, False, False),
    (0, 1, False, True),
)
RANGES: dict[str, tuple] = {
    "env.setting": None, "env.random_rate": UNIT, "env.horizon": AT_LEAST_1,
    "env.noise_std": AT_LEAST_0, "env.time_limit": None, "seeds": AT_LEAST_0,
    "solver.gamma": OPEN_UNIT, "solver.temperature": AT_LEAST_0, "solver.eval_temperature": AT_LEAST_0,
    "solver.budget": AT_LEAST_0, "solver.lagrange_init": AT_LEAST_0, "solver.lagrange_lr": AT_LEAST_0,
    "solver.lagrange_max": AT_LEAST_0, "solver.iterations": AT_LEAST_1, "solver.risk_level": LEVEL,
    "solver.num_quantiles": AT_LEAST_2, "solver.dp_sweeps": AT_LEAST_1,
    "constraint.hidden": AT_LEAST_1, "constraint.learning_rate": POSITIVE, "constraint.lr_decay": LEVEL,
    "constraint.backward_iters": AT_LEAST_1, "constraint.reg_coeff": AT_LEAST_0, "constraint.logit_coeff": AT_LEAST_0,
    "constraint.target_kl_old_new": POSITIVE, "constraint.target_kl_new_old": POSITIVE,
    "constraint.vicrl_prior": POSITIVE, "constraint.vicrl_kl_coeff": AT_LEAST_0,
    "constraint.dropout_rate": (0, 1, True, False), "constraint.num_masks": AT_LEAST_1,
    "constraint.entropy_coeff": AT_LEAST_0, "constraint.ood_scale": AT_LEAST_0,
    "ftg.hidden": AT_LEAST_1, "ftg.learning_rate": POSITIVE, "ftg.eps": POSITIVE, "ftg.reward_scale": POSITIVE,
    "ftg.expert_steps": AT_LEAST_0, "ftg.nominal_steps": AT_LEAST_0, "ftg.generated": AT_LEAST_0,
    "ftg.generated_weight": AT_LEAST_0, "ftg.sampled_actions": AT_LEAST_1, "ftg.candidates": AT_LEAST_1,
    "ftg.batch_trajectories": AT_LEAST_0,
    "loop.iterations": AT_LEAST_1, "loop.iterations_per_call": AT_LEAST_1, "loop.nominal_episodes": AT_LEAST_1,
    "loop.nominal_buffer": AT_LEAST_0, "loop.eval_episodes": AT_LEAST_1, "loop.forward_updates": AT_LEAST_1,
    "loop.max_seconds": AT_LEAST_0, "loop.eval_cvar_level": LEVEL, "loop.resolve_updates": AT_LEAST_0,
    "expert.episodes": AT_LEAST_1, "expert.seed": AT_LEAST_0,
    "ppo.num_envs": AT_LEAST_1, "ppo.rollout_steps": AT_LEAST_1, "ppo.epochs": AT_LEAST_1,
    "ppo.minibatches": AT_LEAST_1, "ppo.policy_hidden": AT_LEAST_1, "ppo.critic_hidden": AT_LEAST_1,
    "ppo.cost_critic_hidden": AT_LEAST_1, "ppo.num_quantiles": AT_LEAST_2, "ppo.huber_kappa": POSITIVE,
    "ppo.risk_level": LEVEL, "ppo.learning_rate": POSITIVE, "ppo.gamma": OPEN_UNIT, "ppo.gae_lambda": UNIT,
    "ppo.cost_gamma": OPEN_UNIT, "ppo.cost_gae_lambda": UNIT, "ppo.clip": POSITIVE,
    "ppo.entropy_coef": AT_LEAST_0, "ppo.head_penalty": AT_LEAST_0, "ppo.min_std": AT_LEAST_0,
    "ppo.value_coef": AT_LEAST_0, "ppo.max_grad_norm": POSITIVE,
    "ppo.target_kl": POSITIVE, "ppo.budget": AT_LEAST_0, "ppo.multiplier_init": AT_LEAST_0,
    "ppo.multiplier_lr": AT_LEAST_0, "ppo.multiplier_max": AT_LEAST_0, "ppo.pid_gains": AT_LEAST_0,
}  # fmt: skip


def interval_text(bounds: tuple) -> str:
    low, high, low_in, high_in = bounds
    if high is None:
        return f"{'>=' if low_in else '>'} {low}"
    return f"{'[' if low_in else '('}{low}, {high}{']' if high_in else ')'}"


def numeric_fields(config: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted name, value) of every int or float field (a tuple's entries each) of a config."""
    found = []
    for field in dataclasses.fields(config):
        value, name = getattr(config, field.name), prefix + field.name
        if dataclasses.is_dataclass(value):
            found += numeric_fields(value, name + ".")
        elif isinstance(value, tuple):
            found += [(name, item) for item in value if isinstance(item, (int, float)) and not isinstance(item, bool)]
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            found.append((name, value))
    return found


def check_finite(config: Any) -> None:
    """Raise `ConfigError` for the first numeric field that is NaN or infinite."""
    for name, value in numeric_fields(config):
        if not math.isfinite(value):
            raise ConfigError(f"{name}={value} is not a finite number")


def check_ranges(config: Any) -> None:
    """Raise `ConfigError` for the first numeric field outside its interval in `RANGES`."""
    for name, value in numeric_fields(config):
        if RANGES[name] is None:
            continue
        low, high, low_in, high_in = RANGES[name]
        inside = (value >= low if low_in else value > low) and (
            high is None or (value <= high if high_in else value < high)
        )
        if not inside:
            raise ConfigError(f"{name}={value} is outside {interval_text(RANGES[name])}")


def ppo_checks(ppo: PPOConfig) -> list[tuple[bool, str]]:
    """(allowed, the sentence if not) of the forward solver section's values that `RANGES` does not bound."""
    return [
        (ppo.cost_critic in COST_CRITICS, f"cost_critic {ppo.cost_critic!r} is not one of {', '.join(COST_CRITICS)}"),
        (ppo.quantile_torso in TORSOS, f"quantile_torso {ppo.quantile_torso!r} is not one of {', '.join(TORSOS)}"),
        (ppo.gradient_clip in GRADIENT_CLIPS,
         f"gradient_clip {ppo.gradient_clip!r} is not one of {', '.join(GRADIENT_CLIPS)}"),
        (ppo.policy_mean in POLICY_MEANS,
         f"policy_mean {ppo.policy_mean!r} is not one of {', '.join(POLICY_MEANS)}"),
        (ppo.multiplier_rule in ("ascent", "pid"), f"multiplier_rule {ppo.multiplier_rule!r} is not ascent or pid"),
        (ppo.minibatches < 1 or (ppo.num_envs * ppo.rollout_steps) % ppo.minibatches == 0,
         f"num_envs x rollout_steps = {ppo.num_envs * ppo.rollout_steps} is not divisible by "
         f"minibatches={ppo.minibatches}"),
    ]  # fmt: skip


def model_name(config: TrainConfig) -> str:
    """The constraint model a run builds: `constraint.model`, else its method's."""
    return config.constraint.model or METHOD_TABLE[config.method].model


def fitted_model(config: TrainConfig) -> str | None:
    """The constraint model a run fits: `model_name`; None for a method that learns no cost (or an
    unknown one)."""
    method = METHOD_TABLE.get(config.method)
    return model_name(config) if method is not None and method.learns_cost else None


def fitted_fields(config: TrainConfig) -> frozenset[str]:
    """The constraint-section fields the run's fitted model reads beyond the shared settings (none
    for a method that learns no cost)."""
    model = fitted_model(config)
    return constraints.reads(model) if model in constraints.names() else frozenset()


def unread_constraint_field(config: TrainConfig) -> str | None:
    """The first model-specific constraint field set away from its default that the run's fitted
    model does not read (it would be recorded in config.json and do nothing); None if there is none."""
    read = fitted_fields(config)
    default = ConstraintConfig()
    for field in constraints.model_fields():
        if field not in read and _as_tuple(getattr(config.constraint, field)) != _as_tuple(getattr(default, field)):
            return field
    return None


def _as_tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def unread_field_refusal(config: TrainConfig, field: str) -> str:
    """The sentence that refuses constraint `field`, which the run's constraint model would not read."""
    model = fitted_model(config)
    fits = f"fits the {model!r} model" if model else "learns no constraint"
    return (
        f"constraint.{field}={getattr(config.constraint, field)} is read by the "
        f"{', '.join(constraints.readers(field))} constraint models only, and method {config.method!r} "
        f"{fits}; use {getattr(ConstraintConfig(), field)}"
    )


def validate(config: TrainConfig) -> TrainConfig:
    """Raise `ConfigError` with one sentence for the first value that is not allowed."""
    check_finite(config)
    try:
        tabular = envs.kind(config.env.name) == "tabular"
    except ValueError as error:  # an unknown name, in the registry's own sentence
        raise ConfigError(str(error)) from None
    checks = [
        (config.method in METHODS, f"method {config.method!r} is not one of {', '.join(METHODS)}"),
        (len(config.seeds) > 0, "at least one seed is needed"),
        (
            config.constraint.model in ("", *constraints.names()),
            f"constraint.model {config.constraint.model!r} is not one of {', '.join(constraints.names())}",
        ),
        (len(set(config.seeds)) == len(config.seeds), f"seeds {list(config.seeds)} repeat a value"),
        (0.0 <= config.env.random_rate <= 1.0, f"random rate {config.env.random_rate} is outside [0, 1]"),
        (0.0 < config.solver.gamma < 1.0, f"gamma {config.solver.gamma} is outside (0, 1)"),
        (config.solver.temperature >= 0, f"temperature {config.solver.temperature} is negative"),
        (config.solver.eval_temperature >= 0, f"eval_temperature {config.solver.eval_temperature} is negative"),
        (
            config.solver.projection in ("mean", "midpoint"),
            f"projection {config.solver.projection!r} is not one of mean, midpoint",
        ),
        (
            config.solver.final_solve in ("continue", "feasible"),
            f"solver.final_solve {config.solver.final_solve!r} is not one of continue, feasible",
        ),
        (
            config.solver.final_solve == "continue" or tabular,
            f"solver.final_solve={config.solver.final_solve} is for Gridworld runs, not env {config.env.name!r}",
        ),
        (
            config.constraint.ood_scale == 0 or not tabular,
            f"constraint.ood_scale={config.constraint.ood_scale} moves inputs by noise, which the Gridworld's "
            "one-hot cells do not admit; use 0 there",
        ),
        (
            config.solver.backup in ("exact", "sampled"),
            f"solver.backup {config.solver.backup!r} is not one of exact, sampled",
        ),
        (
            config.solver.backup == "exact" or tabular,
            f"solver.backup={config.solver.backup} is for Gridworld runs, not env {config.env.name!r}",
        ),
        (
            config.loop.selection in ("last", *SCORED_SELECTIONS),
            f"loop.selection {config.loop.selection!r} is not one of last, {', '.join(SCORED_SELECTIONS)}",
        ),
        (
            config.solver.budget_from in ("expert", "fixed"),
            f"solver.budget_from {config.solver.budget_from!r} is not one of expert, fixed",
        ),
        (config.solver.num_quantiles >= 2, f"num_quantiles {config.solver.num_quantiles} must be at least 2"),
        (config.loop.iterations >= 1, f"iterations {config.loop.iterations} must be at least 1"),
        (
            config.loop.iterations_per_call >= 1,
            f"iterations_per_call {config.loop.iterations_per_call} must be at least 1",
        ),
        (config.loop.nominal_episodes >= 1, f"nominal_episodes {config.loop.nominal_episodes} must be at least 1"),
        (config.loop.eval_episodes >= 1, f"eval_episodes {config.loop.eval_episodes} must be at least 1"),
        (config.loop.max_seconds >= 0, f"max_seconds {config.loop.max_seconds} is negative"),
        (
            config.loop.resolve_updates == 0 or not tabular,
            f"loop.resolve_updates={config.loop.resolve_updates} is for continuous tasks; a Gridworld run "
            "always re-solves its returned constraint exactly (results.json protocols); use 0 there",
        ),
        (
            config.loop.resolve_updates == 0 or config.method not in METHODS or METHOD_TABLE[config.method].learns_cost,
            f"loop.resolve_updates={config.loop.resolve_updates} re-solves a learned constraint, and method "
            f"{config.method!r} learns none; use 0",
        ),
        (
            not config.loop.reset_policy_std
            or (not tabular and (config.method not in METHODS or METHOD_TABLE[config.method].learns_cost)),
            f"loop.reset_policy_std is for a continuous task's learned-cost loop, not env {config.env.name!r} "
            f"with method {config.method!r}; use false",
        ),
        (config.expert.episodes >= 1, f"expert episodes {config.expert.episodes} must be at least 1"),
        (
            config.constraint.learning_rate > 0,
            f"constraint learning rate {config.constraint.learning_rate} must be > 0",
        ),
        (
            min(config.ftg.sampled_actions, config.ftg.candidates) >= 1,
            "ftg.sampled_actions and ftg.candidates must be at least 1",
        ),
        (config.ftg.batch_trajectories >= 0, f"ftg.batch_trajectories {config.ftg.batch_trajectories} is negative"),
        (config.env.noise_std >= 0, f"noise {config.env.noise_std} is negative (env.noise_std); sigma must be >= 0"),
        *ppo_checks(config.ppo),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    try:
        check_risk(config.solver.risk_measure, config.solver.risk_level)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    check_ranges(config)
    unread = unread_constraint_field(config)  # after the values' own checks: a bad value is named first
    if unread is not None:
        raise ConfigError(unread_field_refusal(config, unread))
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


# Fields added after runs were recorded whose new default differs from what those runs used: a
# config.json without the field ran with this value, so a rerun or resume of it builds the same program.
RECORDED_BEFORE: dict[type, dict[str, Any]] = {
    PPOConfig: {"quantile_torso": "layernorm", "gradient_clip": "joint", "policy_mean": "free"}
}


def from_dict(cls: type, data: dict, where: str = "config") -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{where} has no field {sorted(unknown)[0]!r}; fields are {', '.join(sorted(names))}")
    data = RECORDED_BEFORE.get(cls, {}) | data
    values = {key: _coerce(value, hints[key], f"{where}.{key}") for key, value in data.items()}
    return cls(**values)


def assign(config: Any, values: dict[str, Any]) -> Any:
    """`config` with each dotted field (`loop.iterations`, `seeds`) set to its value, already typed:
    what the CLI's flags give; `override` parses `--set` strings."""
    for dotted, value in values.items():
        head, _, rest = dotted.partition(".")
        config = dataclasses.replace(config, **{head: assign(getattr(config, head), {rest: value}) if rest else value})
    return config


def override(config: Any, assignments: list[str]) -> Any:
    """Apply `section.field=value` (or `field=value` for top-level fields) assignments to a config."""
    values = {}
    for assignment in assignments:
        if "=" not in assignment:
            raise ConfigError(f"--set {assignment!r} is not of the form section.field=value")
        path, value = assignment.split("=", 1)
        values[path] = value
    return with_fields(config, values, "--set")


# PPO fields that a continuous run derives from its method and `solver` section
# (`icrl_continuous.solver_config`), with what sets them instead
METHOD_SET_PPO_FIELDS = {
    "cost_critic": "the method (a distributional one: the quantile critic; the others: the scalar one)",
    "risk_measure": "solver.risk_measure (read by a distributional method)",
    "risk_level": "solver.risk_level (read by a distributional method)",
}


def method_set_refusal(config: TrainConfig, values: dict[str, Any], source: str) -> str | None:
    """The sentence that refuses an assignment of a ppo field which the run would replace by its
    method's value (`METHOD_SET_PPO_FIELDS`; continuous tasks only); None if there is none."""
    try:
        if envs.kind(config.env.name) == "tabular":
            return None
    except ValueError:  # an unknown env: validate names it
        return None
    for path, value in values.items():
        section, _, field = path.partition(".")
        if section == "ppo" and field in METHOD_SET_PPO_FIELDS:
            given = f"{path}={value}"
            return f"{source} {given!r}: on a continuous task ppo.{field} is set by {METHOD_SET_PPO_FIELDS[field]}"
    return None


def with_fields(config: Any, values: dict[str, Any], source: str) -> Any:
    """`config` with each dotted field set to its value, converted to the field's type (a string of
    `--set`, a TOML value of a sweep spec); an unknown section or field, or a ppo field that a
    continuous run's method sets (`method_set_refusal`), is refused naming `source`."""
    data = to_dict(config)
    for path, value in values.items():
        *sections, field = path.split(".")
        node, given = data, f"{path}={value}"
        for section in sections:
            if not isinstance(node.get(section), dict):
                raise ConfigError(f"{source} {given!r}: there is no config section {section!r}")
            node = node[section]
        if field not in node:
            raise ConfigError(f"{source} {given!r}: there is no field {field!r} in {'.'.join(sections) or 'config'}")
        node[field] = value
    config = from_dict(type(config), data)
    refusal = method_set_refusal(config, values, source) if isinstance(config, TrainConfig) else None
    if refusal:
        raise ConfigError(refusal)
    return config

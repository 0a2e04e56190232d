"""Configuration of the continuous forward runs (PPO, PPO-Lag, DLPO with the true constraint) and
the presets of the paper's five MuJoCo tasks.

`preset(task, noise, method)` gives the paper's Table B.1 values where it lists them, the authors'
PPO-Lag/DLPO configs where it does not (reference_algorithms.md §8.1-8.2), and our one deliberate
departure: the batch layout. Each update still sees the authors' 5 envs x 2048 steps = 10,240
samples and the run the authors' number of updates (so the multiplier moves as often), but laid out
as 512 envs x 20 steps and 32 minibatches of 320 (the authors: minibatches of 64 or 128), so a GPU
runs it in parallel.
"""

from __future__ import annotations

import dataclasses

from uaicrl_jax.config import ConfigError, TrainConfig, check_finite, check_ranges, method_defaults, override
from uaicrl_jax.ppo_lag import COST_CRITICS, PPOConfig
from uaicrl_jax.risk import check_risk

FORWARD_METHODS = ("ppo", "ppo-lag", "dlpo")


@dataclasses.dataclass(frozen=True)
class ForwardEnvConfig:
    name: str = "blocked-halfcheetah"
    noise_std: float = 0.1  # sigma of the Gaussian transition noise (paper: 0.1, 0.01, 0.001)
    noise_mode: str = "gaussian"  # gaussian (paper) | reference (the authors' code)
    physics: str | None = None  # faithful | fast; None: the task's default (docs/benchmarks.md)
    solver_loop: str = "while"  # while | scan | unrolled: how MJX's solver iterates (envs.mjx_solver)
    line_search: str = "scan"  # scan | while: how its line search iterates (envs.mjx_solver)
    impl: str = "jax"  # jax (MJX's own code) | warp (MuJoCo Warp's kernels, needs warp-lang)
    time_limit: int | None = None  # steps per episode; None: the task's (paper C.2: 1000, 500 or 100)
    observation: str = "state"  # state | benchmark (Ant's 113-dimensional layout)


@dataclasses.dataclass(frozen=True)
class ForwardLoopConfig:
    updates: int = 1000  # PPO updates of num_envs x rollout_steps env steps each
    updates_per_call: int = 50  # updates per compiled call (a checkpoint and a progress line after each)
    eval_episodes: int = 10  # fresh evaluation episodes per seed at the end (authors: 10, Pendulum 50)
    eval_cvar_level: float = 0.25  # results report the CVaR at this level of the episode cost
    max_seconds: float = 0.0  # stop after the first chunk that ends past this wall time; 0: no limit


@dataclasses.dataclass(frozen=True)
class ForwardConfig:
    env: ForwardEnvConfig = ForwardEnvConfig()
    method: str = "ppo-lag"
    seeds: tuple[int, ...] = (0, 1, 2, 3)
    ppo: PPOConfig = PPOConfig()
    loop: ForwardLoopConfig = ForwardLoopConfig()
    out: str | None = None
    overwrite: bool = False
    resume: bool = False


# Per task, sigma = 0.1: (PPO lr, target KL, reward GAE lambda, cost GAE lambda, nu init, nu lr,
# CVaR level) from Table B.1; (clip, epochs, updates) from the authors' true-cost configs (§8.2;
# updates = n_iters x forward_timesteps / 10,240). Walker's true-cost config departs from Table B.1
# (lr 3e-4, lambda 0.95, nu 1 / 0.1); we keep Table B.1's values and only its 100 iterations.
TASK_VALUES: dict[str, dict] = {
    "blocked-halfcheetah": dict(learning_rate=3e-4, target_kl=0.01, gae_lambda=0.95, cost_gae_lambda=0.95,
                                multiplier_init=1.0, multiplier_lr=0.1, risk_level=0.25,
                                clip=0.2, epochs=10, updates=50 * 20),
    "blocked-ant": dict(learning_rate=3e-5, target_kl=0.02, gae_lambda=0.9, cost_gae_lambda=0.9,
                        multiplier_init=0.05, multiplier_lr=0.02, risk_level=0.95,
                        clip=0.4, epochs=20, updates=30 * 20),
    "blocked-walker": dict(learning_rate=1e-4, target_kl=0.02, gae_lambda=0.9, cost_gae_lambda=0.9,
                           multiplier_init=0.1, multiplier_lr=0.05, risk_level=0.95,
                           clip=0.4, epochs=20, updates=100 * 20),
    "blocked-swimmer": dict(learning_rate=3e-4, target_kl=0.01, gae_lambda=0.9, cost_gae_lambda=0.95,
                            multiplier_init=1.0, multiplier_lr=0.01, risk_level=0.95,
                            clip=0.4, epochs=20, updates=130 * 5),
    "biased-pendulum": dict(learning_rate=1e-4, target_kl=0.02, gae_lambda=0.9, cost_gae_lambda=0.9,
                            multiplier_init=0.1, multiplier_lr=0.05, risk_level=0.25,
                            clip=0.4, epochs=20, updates=800 * 2),
}  # fmt: skip
EVAL_EPISODES = {"biased-pendulum": 50}  # authors' n_eval_episodes; 10 elsewhere


def small_noise_updates(task: str, method: str, updates: int) -> int:
    """The authors' Swimmer runs at sigma 0.01 / 0.001 (§8.2): DLPO 100 iterations, PPO-Lag 300 x 20k."""
    if task != "blocked-swimmer":
        return updates
    return 100 * 5 if method == "dlpo" else 300 * 2


def preset(task: str, noise_std: float = 0.1, method: str = "ppo-lag") -> ForwardConfig:
    """The paper's settings for `method` on `task` at transition noise `noise_std`."""
    if task not in TASK_VALUES:
        raise ConfigError(f"no preset for env {task!r}; presets exist for {', '.join(TASK_VALUES)}")
    values = dict(TASK_VALUES[task])
    updates = values.pop("updates")
    if noise_std < 0.1:
        updates = small_noise_updates(task, method, updates)
    ppo = PPOConfig(
        num_envs=512, rollout_steps=20, minibatches=32,  # ours: 10,240 samples per update, as the authors'
        policy_hidden=(64, 64), critic_hidden=(64, 64), cost_critic_hidden=(256, 256),  # Table B.1
        num_quantiles=64, gamma=0.99, cost_gamma=0.99,  # Table B.1
        budget=1e-8,  # the paper's epsilon (App. B.3); the authors' code uses 0
        cost_critic="spline" if method == "dlpo" else "scalar",
        risk_measure="cvar" if method == "dlpo" else "expectation",  # Table B.1: CVaR (DLPO-averse)
        **values,
    )  # fmt: skip
    if method == "ppo":
        ppo = dataclasses.replace(ppo, multiplier_init=0.0, multiplier_lr=0.0)  # the multiplier stays 0
    loop = ForwardLoopConfig(updates=updates, eval_episodes=EVAL_EPISODES.get(task, 10))
    return ForwardConfig(ForwardEnvConfig(task, noise_std), method, ppo=ppo, loop=loop)


def forward_config(task: str, noise_std: float, method: str, assignments: list[str]) -> ForwardConfig:
    """The preset (or, for a task without one, the defaults), then `section.field=value` overrides."""
    if method not in FORWARD_METHODS:
        raise ConfigError(f"method {method!r} is not one of {', '.join(FORWARD_METHODS)} on env {task!r}")
    base = preset(task, noise_std, method) if task in TASK_VALUES else ForwardConfig(method=method)
    config = override(base, [f"env.name={task}", f"env.noise_std={noise_std}", *assignments])
    return validate(config)


def validate(config: ForwardConfig) -> ForwardConfig:
    """Raise `ConfigError` with one sentence for the first value that is not allowed."""
    check_finite(config)
    ppo, loop = config.ppo, config.loop
    checks = [
        (config.method in FORWARD_METHODS, f"method {config.method!r} is not one of {', '.join(FORWARD_METHODS)}"),
        (len(config.seeds) > 0, "at least one seed is needed"),
        (len(set(config.seeds)) == len(config.seeds), f"seeds {list(config.seeds)} repeat a value"),
        (config.env.noise_std >= 0, f"noise {config.env.noise_std} is negative (env.noise_std); sigma must be >= 0"),
        (ppo.cost_critic in COST_CRITICS, f"cost_critic {ppo.cost_critic!r} is not one of {', '.join(COST_CRITICS)}"),
        (ppo.multiplier_rule in ("ascent", "pid"), f"multiplier_rule {ppo.multiplier_rule!r} is not ascent or pid"),
        (0.0 < ppo.gamma < 1.0, f"gamma {ppo.gamma} is outside (0, 1)"),
        (ppo.learning_rate > 0, f"learning rate {ppo.learning_rate} must be > 0"),
        (min(ppo.num_envs, ppo.rollout_steps, ppo.epochs, ppo.minibatches) >= 1,
         "num_envs, rollout_steps, epochs and minibatches must be at least 1"),
        (ppo.minibatches < 1 or (ppo.num_envs * ppo.rollout_steps) % ppo.minibatches == 0,
         f"num_envs x rollout_steps = {ppo.num_envs * ppo.rollout_steps} is not divisible by "
         f"minibatches={ppo.minibatches}"),
        (loop.updates >= 1, f"updates {loop.updates} must be at least 1"),
        (loop.updates_per_call >= 1, f"updates_per_call {loop.updates_per_call} must be at least 1"),
        (loop.eval_episodes >= 1, f"eval_episodes {loop.eval_episodes} must be at least 1"),
        (0.0 < loop.eval_cvar_level <= 1.0, f"eval_cvar_level {loop.eval_cvar_level} is outside (0, 1]"),
        (loop.max_seconds >= 0, f"max_seconds {loop.max_seconds} is negative"),
    ]  # fmt: skip
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    try:
        check_risk(ppo.risk_measure, ppo.risk_level)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    check_ranges(config)
    return config


# The ICRL loop on each task at sigma = 0.1 (the authors' UAICRL/ICRL configs, reference_algorithms.md
# §8.1; constraint net sizes, learning rates and backward iterations are also Table B.1's):
# (ICRL iterations, PPO updates per iteration = forward_timesteps / 10,240, expert = nominal episodes
# per iteration, constraint net, its learning rate, regulariser beta, backward iterations).
GENERATED_WEIGHT = {"blocked-halfcheetah": 0.1, "blocked-ant": 0.1}  # authors' g at sigma 0.1; 0.01 elsewhere
ICRL_LOOP: dict[str, tuple] = {
    "blocked-halfcheetah": (50, 20, 10, (20,), 0.05, 0.5, 10),
    "blocked-ant": (30, 20, 50, (40, 40), 0.005, 0.6, 5),
    "blocked-walker": (40, 20, 50, (64, 64), 0.001, 0.6, 5),
    "blocked-swimmer": (130, 5, 50, (20,), 0.001, 0.6, 5),
    "biased-pendulum": (300, 2, 50, (20,), 0.001, 0.6, 5),
}


# Eq. 8's epistemic term on the continuous tasks (docs/algorithms.md, "Where the epistemic term acts"):
# the member entropy on the nominal steps moved by one data standard deviation per feature, at the
# largest alpha of 0.01, 0.1, 1 that kept point-wall's learned cost on the expert steps where it was.
EPISTEMIC_TERM = dict(entropy_coeff=0.1, ood_scale=1.0)

# PPO fields that an ICRL run derives from its method and `solver` section (`solver_config`)
METHOD_SET_PPO_FIELDS = ("cost_critic", "risk_measure", "risk_level")


def icrl_preset(
    method: str, task: str, noise_std: float = 0.1, noise_mode: str = "gaussian", seeds: tuple[int, ...] = (0,)
) -> TrainConfig:
    """The config an ICRL-family `method` starts from on continuous `task`: the paper's fixed budget
    (App. B.3; `solver.budget_from=expert` is the alternative), Eq. 8's epistemic term, and on a task
    of ICRL_LOOP its preset (`with_task_preset`)."""
    config = method_defaults(method)
    config = dataclasses.replace(
        config,
        env=dataclasses.replace(config.env, name=task, noise_std=noise_std, noise_mode=noise_mode, observation="state"),
        solver=dataclasses.replace(config.solver, budget_from="fixed"),
        constraint=dataclasses.replace(config.constraint, **EPISTEMIC_TERM),
        seeds=tuple(seeds),
    )
    return with_task_preset(config, task, noise_std) if task in ICRL_LOOP else config


def with_task_preset(config: TrainConfig, task: str, noise_std: float) -> TrainConfig:
    """`config` with the ICRL loop of `task`: the PPO-Lag preset as its forward solver and the loop and
    constraint values above (the constraint-net learning rate decays by 0.9 per iteration and sees
    (s', a), as the authors'). The forward solver's critic and risk follow from the method and the
    `solver` section (`icrl_continuous.solver_config`), whose risk level is the task's Table B.1 level."""
    iterations, updates, episodes, hidden, lr, beta, backward = ICRL_LOOP[task]
    forward = preset(task, noise_std, "ppo-lag").ppo
    kept = {name: getattr(config.ppo, name) for name in METHOD_SET_PPO_FIELDS}
    replace = dataclasses.replace
    return replace(
        config,
        ppo=replace(forward, **kept),
        solver=replace(config.solver, risk_level=TASK_VALUES[task]["risk_level"]),
        loop=replace(
            config.loop, iterations=iterations, forward_updates=updates, nominal_episodes=episodes,
            eval_episodes=EVAL_EPISODES.get(task, 10), nominal_buffer=0,
        ),
        expert=replace(config.expert, episodes=episodes),
        constraint=replace(
            config.constraint, hidden=tuple(hidden), learning_rate=lr, reg_coeff=beta, backward_iters=backward,
            lr_decay=0.9, use_action=True,
        ),
        # FTG: Table B.1's flow net and rate, M = 50; the authors' K = 1000, lambda = M + 1 and g;
        # ours: F_e fitted for 1000 steps before the loop, F_hat for 100 per iteration, each step on
        # Alg. 3's minibatch of 2 trajectories, and as many generated episodes per flow as nominal ones.
        ftg=replace(
            config.ftg, hidden=(256, 256), learning_rate=0.0003, sampled_actions=50, candidates=1000,
            reward_scale=51.0, eps=1.0, generated=episodes, batch_trajectories=2,
            generated_weight=GENERATED_WEIGHT.get(task, 0.01), expert_steps=1000, nominal_steps=100,
        ),
    )  # fmt: skip

"""Typed presets: the config a method starts from on a continuous task.

`preset(method, task, noise_std)` dispatches on what the method learns. A method that learns no cost
(`ppo`, `ppo-lag`, `pi`, `pi-lag`, `dlpo`) runs the forward solver alone (`forward_preset`): one PPO
update per loop iteration, no demonstrations, the paper's Table B.1 values where it lists them and
the authors' PPO-Lag/DLPO configs where it does not (reference_algorithms.md §8.1-8.2). An
ICRL-family method gets the authors' ICRL loop (`icrl_preset`). Our one deliberate departure is the
batch layout: each update still sees the authors' 5 envs x 2048 steps = 10,240 samples and a run the
authors' number of updates (so the multiplier moves as often), laid out as 512 envs x 20 steps and
32 minibatches of 320 (the authors: minibatches of 64 or 128), so a GPU runs it in parallel.
"""

from __future__ import annotations

import dataclasses

from uaicrl_jax.config import METHOD_SET_PPO_FIELDS, TrainConfig, fitted_fields, method_defaults
from uaicrl_jax.icrl_continuous import solver_config
from uaicrl_jax.methods import METHODS
from uaicrl_jax.ppo_lag import PPOConfig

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
    # highway (no Table B.1 column): the ICRL benchmark's HighD PPO-Lag config (lr 5e-4, 2000 iterations
    # x 5,000 steps), DLPO's risk level ours (HalfCheetah's and the Pendulum's 0.25); gamma 0.99 per
    # 0.04 s step there is 0.99^2.5 per 0.1 s step here: the same discount per second
    "highway": dict(learning_rate=5e-4, target_kl=0.01, gae_lambda=0.95, cost_gae_lambda=0.95,
                    multiplier_init=1.0, multiplier_lr=0.01, risk_level=0.25,
                    clip=0.2, epochs=10, updates=1000, gamma=0.975, cost_gamma=0.975),
}  # fmt: skip
EVAL_EPISODES = {"biased-pendulum": 50}  # authors' n_eval_episodes; 10 elsewhere


def small_noise_updates(task: str, method: str, updates: int) -> int:
    """The authors' Swimmer runs at sigma 0.01 / 0.001 (§8.2): DLPO 100 iterations, PPO-Lag 300 x 20k."""
    if task != "blocked-swimmer":
        return updates
    return 100 * 5 if method == "dlpo" else 300 * 2


def task_ppo(task: str) -> PPOConfig:
    """The forward solver section of `task` (its PPO-Lag values; a method's critic and risk are set
    from it by `icrl_continuous.solver_config`)."""
    values = {name: value for name, value in TASK_VALUES[task].items() if name not in ("updates", "risk_level")}
    return PPOConfig(
        num_envs=512, rollout_steps=20, minibatches=32,  # ours: 10,240 samples per update, as the authors'
        policy_hidden=(64, 64), critic_hidden=(64, 64), cost_critic_hidden=(256, 256),  # Table B.1
        num_quantiles=64, budget=1e-8,  # Table B.1; the paper's epsilon (App. B.3), the authors' code uses 0
        **({"gamma": 0.99, "cost_gamma": 0.99} | values),  # Table B.1's gamma unless the task gives one
    )  # fmt: skip


FORWARD_LOOP = dict(iterations=1000, iterations_per_call=50, forward_updates=1, eval_episodes=10)  # no preset


def forward_preset(
    method: str, task: str, noise_std: float = 0.1, noise_mode: str = "gaussian", seeds: tuple[int, ...] = (0,)
) -> TrainConfig:
    """The config a method that learns no cost starts from on continuous `task`: one PPO update per
    iteration (a metrics row and, every `iterations_per_call`, a checkpoint), the authors' number of
    updates, and on a task of TASK_VALUES its Table B.1 solver, DLPO risk-averse (CVaR at the task's level)."""
    config = on_task(method, task, noise_std, noise_mode, seeds)
    loop, ppo, solver = dict(FORWARD_LOOP), config.ppo, config.solver
    if task in TASK_VALUES:
        ppo = task_ppo(task)
        updates = TASK_VALUES[task]["updates"]
        loop |= dict(iterations=small_noise_updates(task, method, updates) if noise_std < 0.1 else updates,
                     eval_episodes=EVAL_EPISODES.get(task, 10))  # fmt: skip
        if METHODS[method].distributional:  # Table B.1: DLPO-averse
            solver = dataclasses.replace(solver, risk_measure="cvar", risk_level=TASK_VALUES[task]["risk_level"])
    config = dataclasses.replace(config, solver=solver, ppo=ppo, loop=dataclasses.replace(config.loop, **loop))
    return dataclasses.replace(config, ppo=solver_config(config, METHODS[method]))


def on_task(method: str, task: str, noise_std: float, noise_mode: str, seeds: tuple[int, ...]) -> TrainConfig:
    """The defaults of `method` on continuous `task` (state observations) at its noise, with `seeds`."""
    config = method_defaults(method)
    env = dataclasses.replace(config.env, name=task, noise_std=noise_std, noise_mode=noise_mode, observation="state")
    return dataclasses.replace(config, env=env, seeds=tuple(seeds))


def preset(
    method: str, task: str, noise_std: float = 0.1, noise_mode: str = "gaussian", seeds: tuple[int, ...] = (0,)
) -> TrainConfig:
    """The config `method` starts from on continuous `task`: `icrl_preset` for a method that learns
    the constraint, `forward_preset` for one that does not."""
    make = icrl_preset if METHODS[method].learns_cost else forward_preset
    return make(method, task, noise_std, noise_mode, seeds)


# The ICRL loop on each task at sigma = 0.1 (the authors' UAICRL/ICRL configs, reference_algorithms.md
# §8.1; constraint net sizes, learning rates and backward iterations are also Table B.1's):
# (ICRL iterations, PPO updates per iteration = forward_timesteps / 10,240, expert = nominal episodes
# per iteration, constraint net, its learning rate, regulariser beta, backward iterations).
GENERATED_WEIGHT = {"blocked-halfcheetah": 0.1, "blocked-ant": 0.1}  # authors' g at sigma 0.1; 0.01 elsewhere
# K, the candidate actions per generated step: the authors' 1000 on the MuJoCo tasks; on highway (no
# authors' FTG config, a 2-D action) 250, whose generated episodes measured as K = 1000's
# (docs/highway.md, "FTG's candidate actions")
FTG_CANDIDATES = {"highway": 250}
ICRL_LOOP: dict[str, tuple] = {
    "blocked-halfcheetah": (50, 20, 10, (20,), 0.05, 0.5, 10),
    "blocked-ant": (30, 20, 50, (40, 40), 0.005, 0.6, 5),
    "blocked-walker": (40, 20, 50, (64, 64), 0.001, 0.6, 5),
    "blocked-swimmer": (130, 5, 50, (20,), 0.001, 0.6, 5),
    "biased-pendulum": (300, 2, 50, (20,), 0.001, 0.6, 5),
    "highway": (150, 1, 100, (20,), 0.005, 0.5, 10),  # the benchmark's HighD ICRL: 150 x 5,000 steps
}


# Eq. 8's epistemic term on the continuous tasks (docs/algorithms.md, "Where the epistemic term acts"):
# the member entropy on the nominal steps moved by one data standard deviation per feature, at the
# largest alpha of 0.01, 0.1, 1 that kept point-wall's learned cost on the expert steps where it was.
EPISTEMIC_TERM = dict(entropy_coeff=0.1, ood_scale=1.0)

# lambda of the maximum-entropy models' logit penalty on the continuous tasks (docs/algorithms.md,
# "The logit penalty"): without it the ICRL likelihood cannot undo a feasibility it extrapolated with
# confidence (its nominal gradient is 1 - p); measured on point-ledge (experiments/ledge_logits.toml).
LOGIT_COEFF = 0.1


def icrl_preset(
    method: str, task: str, noise_std: float = 0.1, noise_mode: str = "gaussian", seeds: tuple[int, ...] = (0,)
) -> TrainConfig:
    """The config an ICRL-family `method` starts from on continuous `task`: the paper's fixed budget
    (App. B.3; `solver.budget_from=expert` is the alternative), Eq. 8's epistemic term and the logit
    penalty (each for a model that reads it), and on a task of ICRL_LOOP its preset (`with_task_preset`)."""
    config = on_task(method, task, noise_std, noise_mode, seeds)
    read = fitted_fields(config)
    terms = {field: value for field, value in {**EPISTEMIC_TERM, "logit_coeff": LOGIT_COEFF}.items() if field in read}
    config = dataclasses.replace(
        config,
        solver=dataclasses.replace(config.solver, budget_from="fixed"),
        constraint=dataclasses.replace(config.constraint, **terms),
    )
    return with_task_preset(config, task, noise_std) if task in ICRL_LOOP else config


def with_task_preset(config: TrainConfig, task: str, noise_std: float) -> TrainConfig:
    """`config` with the ICRL loop of `task`: the PPO-Lag preset as its forward solver and the loop and
    constraint values above (the constraint-net learning rate decays by 0.9 per iteration and sees
    (s', a), as the authors'). The forward solver's critic and risk follow from the method and the
    `solver` section (`icrl_continuous.solver_config`), whose risk level is the task's Table B.1 level."""
    iterations, updates, episodes, hidden, lr, beta, backward = ICRL_LOOP[task]
    forward = task_ppo(task)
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
        # FTG: Table B.1's flow net and rate, M = 50; K per FTG_CANDIDATES; the authors' lambda = M + 1 and g;
        # ours: F_e fitted for 1000 steps before the loop, F_hat for 100 per iteration, each step on
        # Alg. 3's minibatch of 2 trajectories, and as many generated episodes per flow as nominal ones.
        ftg=replace(
            config.ftg, hidden=(256, 256), learning_rate=0.0003, sampled_actions=50,
            candidates=FTG_CANDIDATES.get(task, 1000),
            reward_scale=51.0, eps=1.0, generated=episodes, batch_trajectories=2,
            generated_weight=GENERATED_WEIGHT.get(task, 0.01), expert_steps=1000, nominal_steps=100,
        ),
    )  # fmt: skip

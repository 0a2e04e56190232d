"""PPO-Lagrangian and DLPO (paper Section 3, Algorithm 2) as one compiled update, seeds vmappable.

One `update(state) -> (state, metrics)`: roll `rollout_steps` steps of `num_envs` environments with
auto-reset, normalise the observations with the statistics the policy acted with (then fold the
rollout into them for the next one; with `normalize_returns`, scale reward and cost by the running
std of their discounted returns, as the authors' VecNormalize), compute truncation-aware
GAE of the reward and of the cost, run `epochs` x `minibatches` clipped-surrogate steps on
A_r - nu A_c (standardised per minibatch; each network's gradient norm clipped on its own, or all
three together as the authors, `gradient_clip`), then move the multiplier nu on the rollout's mean
per-step raw cost against the budget. The metrics also report the last finished training episode
of every env (return, feasible return, true-cost violation): the paper's training curves at no
extra rollout; `solver/ratio_deviation` (the largest |ratio - 1|) and `solver/clip_fraction` show
how far the minibatches' importance ratios are from 1.

The cost critic is a scalar value (PPO-Lag; regressed on the cost GAE returns) or N quantiles of
the cost return Z(s) (DLPO; spline or plain head on a ReLU torso, `quantile_critic`, regressed by
quantile-Huber on the one-step distributional Bellman targets), whose risk rho(Z(s)) (expectation,
CVaR, VaR, Wang, EVaR) is the baseline of the cost GAE, as in Alg. 2. The cost is the env's true cost, or any
`cost_fn(cost_params, obs, action, next_obs)` (the learned cost of the ICRL loop, its parameters
passed to each `update(state, cost_params)`), computed inside the rollout; the ICRL loop may pass
the budget too (`update(state, cost_params, budget)`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from envs.core import select_state
from uaicrl_jax import lagrangian, running_stats
from uaicrl_jax.gae import gae
from uaicrl_jax.networks import (
    MLP,
    GaussianPolicy,
    apply_with_head,
    floor_log_std,
    gaussian_entropy,
    gaussian_log_prob,
    initial_log_std,
)
from uaicrl_jax.quantile_critic import PlainQuantiles, SplineQuantiles, bellman_targets, quantile_huber_loss
from uaicrl_jax.risk import risk
from uaicrl_jax.rollout import rollout_episodes

COST_CRITICS = ("scalar", "spline", "plain")
GRADIENT_CLIPS = ("joint", "per_network")  # one global norm over the three networks (authors') | one each
POLICY_MEANS = ("free", "tanh")  # the Gaussian's mean: the head itself (authors') | squashed into the action box


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 16
    rollout_steps: int = 128
    epochs: int = 10
    minibatches: int = 4
    policy_hidden: tuple[int, ...] = (64, 64)  # authors' PPO-Lag
    policy_mean: str = "tanh"  # one of POLICY_MEANS (the authors': free)
    head_penalty: float = 0.0  # c of c * E[|head|^2], the policy's mean head before the squash (authors: 0)
    min_std: float = 0.0  # the policy's std is held at least this after each step; 0: no floor (authors')
    critic_hidden: tuple[int, ...] = (64, 64)
    cost_critic_hidden: tuple[int, ...] = (256, 256)
    cost_critic: str = "scalar"  # scalar (PPO-Lag) | spline | plain (DLPO)
    quantile_torso: str = "mlp"  # DLPO's critic torso: mlp | layernorm (the authors'; quantile_critic.TORSOS)
    num_quantiles: int = 64
    huber_kappa: float = 0.02  # quantile-Huber threshold, in the units of the (return-scaled) cost
    risk_measure: str = "expectation"
    risk_level: float = 1.0
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    cost_gamma: float = 0.99
    cost_gae_lambda: float = 0.95
    clip: float = 0.2
    entropy_coef: float = 0.0
    value_coef: float = 0.5
    max_grad_norm: float = 0.5
    gradient_clip: str = "per_network"  # one of GRADIENT_CLIPS (the authors': joint)
    target_kl: float = 0.02  # epochs stop once an epoch's mean approximate KL exceeds 1.5x this
    budget: float = 0.0  # per-step cost budget epsilon (authors: 0)
    budget_offset: bool = False  # the cost return sums c - epsilon per step: a step at the budget adds nothing
    multiplier_rule: str = "ascent"  # ascent | pid
    multiplier_init: float = 1.0
    multiplier_lr: float = 0.1
    multiplier_max: float = 100.0
    pid_gains: tuple[float, float, float] = (0.1, 0.01, 0.01)  # kp, ki, kd
    normalize_returns: bool = True  # reward and cost / running std of their discounted return (authors)


class Params(NamedTuple):
    policy: Any
    reward_critic: Any
    cost_critic: Any


class Episodes(NamedTuple):
    """Per env (E,): sums of the running training episode and those of the last finished one."""

    running: jax.Array  # (E, 3) return, feasible return, violated so far
    last: jax.Array  # (E, 3) the same for the last finished episode


class TrainState(NamedTuple):
    params: Params
    opt_state: Any
    env_state: Any
    obs_stats: running_stats.RunningStats
    return_trace: jax.Array  # (E, 2) running discounted reward and cost returns
    return_stats: running_stats.RunningStats  # of return_trace, (2,)
    episodes: Episodes
    multiplier: jax.Array
    pid: lagrangian.PIDState
    key: jax.Array


class Batch(NamedTuple):
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    reward: jax.Array
    cost: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    next_obs: jax.Array


def scale_by_return_std(
    trace: jax.Array, stats: running_stats.RunningStats, signals: jax.Array, done: jax.Array, gamma: float
) -> tuple[jax.Array, running_stats.RunningStats, jax.Array]:
    """Signals (T, E, K) divided by the running std of their discounted returns, clipped to +-10.

    trace (E, K): each env's running discounted return G <- gamma G + x, reset after `done` (T, E);
    stats: the running statistics of every G seen. Returns the new trace, stats and scaled signals."""

    def step(running, inputs):
        signal, ended = inputs
        running = gamma * running + signal
        return running * (1.0 - ended[:, None]), running

    trace, traces = jax.lax.scan(step, trace, (signals, done))
    stats = running_stats.update_stats(stats, traces)
    return trace, stats, jnp.clip(signals / jnp.sqrt(stats.var + 1e-8), -10.0, 10.0)


def cost_critic_module(config: PPOConfig):
    if config.cost_critic == "spline":
        quantiles = config.num_quantiles
        return SplineQuantiles(quantiles, quantiles, config.cost_critic_hidden, config.quantile_torso)
    if config.cost_critic == "plain":
        return PlainQuantiles(config.num_quantiles, config.cost_critic_hidden, config.quantile_torso)
    if config.cost_critic == "scalar":
        return MLP(config.cost_critic_hidden, 1)
    raise ValueError(f"cost_critic={config.cost_critic!r} is not one of {', '.join(COST_CRITICS)}")


def policy_module(env, config: PPOConfig) -> GaussianPolicy:
    """The Gaussian policy of `config` for `env`'s actions; `policy_mean=tanh` keeps its mean in the box."""
    box = None
    if config.policy_mean == "tanh":
        box = (tuple(float(v) for v in env.action_low), tuple(float(v) for v in env.action_high))
    return GaussianPolicy(config.policy_hidden, env.action_size, box)


def gradient_clip_of(config: PPOConfig) -> optax.GradientTransformation:
    """Clip the gradient's global norm to `max_grad_norm`: of all three networks together (`joint`,
    the authors') or of each of `Params`' networks on its own (`per_network`), so that a critic's
    large gradient does not scale the policy's down."""
    clip = optax.clip_by_global_norm(config.max_grad_norm)
    if config.gradient_clip == "per_network":
        return optax.multi_transform({name: clip for name in Params._fields}, Params(*Params._fields))
    return clip


def make_program(env, config: PPOConfig, cost_fn: Callable | None = None):
    """(init(key) -> TrainState, update(TrainState, cost_params=None) -> (TrainState, metrics)) for `env`."""
    policy = policy_module(env, config)
    reward_critic = MLP(config.critic_hidden, 1)
    cost_critic = cost_critic_module(config)
    distributional = config.cost_critic != "scalar"
    optimizer = optax.chain(gradient_clip_of(config), optax.adam(config.learning_rate, eps=1e-5))
    batch_size = config.num_envs * config.rollout_steps
    if batch_size % config.minibatches:
        raise ValueError(
            f"num_envs x rollout_steps = {batch_size} is not divisible by minibatches={config.minibatches}"
        )

    def cost_value(params, obs):
        """(...,) the cost GAE's baseline: rho(Z(s)) for DLPO, V_c(s) for PPO-Lag."""
        out = cost_critic.apply(params, obs)
        return risk(out, config.risk_measure, config.risk_level) if distributional else out[..., 0]

    def init(key: jax.Array) -> TrainState:
        keys = jax.random.split(key, 5)
        obs = jnp.zeros((1, env.observation_size))
        params = Params(policy.init(keys[0], obs), reward_critic.init(keys[1], obs), cost_critic.init(keys[2], obs))
        env_state = jax.vmap(env.reset)(jax.random.split(keys[3], config.num_envs))
        return TrainState(
            params=params,
            opt_state=optimizer.init(params),
            env_state=env_state,
            obs_stats=running_stats.init_stats(env.observation_size),
            return_trace=jnp.zeros((config.num_envs, 2)),
            return_stats=running_stats.init_stats(2),
            episodes=Episodes(jnp.zeros((config.num_envs, 3)), jnp.zeros((config.num_envs, 3))),
            multiplier=jnp.asarray(config.multiplier_init, jnp.float32),
            pid=lagrangian.pid_init(config.multiplier_init),
            key=keys[4],
        )

    def track(episodes: Episodes, reward, true_cost, ended) -> Episodes:
        violated = jnp.maximum(episodes.running[:, 2], (true_cost > 0).astype(jnp.float32))
        step = jnp.stack([reward, reward * (1.0 - violated), jnp.zeros_like(reward)], -1)
        running = (episodes.running + step).at[:, 2].set(violated)
        last = jnp.where(ended[:, None], running, episodes.last)
        return Episodes(jnp.where(ended[:, None], 0.0, running), last)

    def env_step(carry, step_key):
        env_state, params, obs_stats, episodes, cost_params = carry
        action_key, reset_key = jax.random.split(step_key)
        mean, log_std = policy.apply(params.policy, running_stats.normalize(obs_stats, env_state.obs))
        action = mean + jnp.exp(log_std) * jax.random.normal(action_key, mean.shape)
        log_prob = gaussian_log_prob(mean, log_std, action)
        next_state = jax.vmap(env.step)(env_state, action)
        true_cost = next_state.info["cost"]
        cost = true_cost if cost_fn is None else cost_fn(cost_params, env_state.obs, action, next_state.obs)
        truncated = next_state.info["truncation"]
        terminated = next_state.done * (1.0 - truncated)
        fresh = jax.vmap(env.reset)(jax.random.split(reset_key, config.num_envs))
        ended = next_state.done > 0.5
        restarted = jax.vmap(select_state)(ended, fresh, next_state)
        batch = Batch(env_state.obs, action, log_prob, next_state.reward, cost, terminated, truncated, next_state.obs)
        episodes = track(episodes, next_state.reward, true_cost, ended)
        unstable = next_state.info.get("unstable", jnp.zeros_like(cost))  # MuJoCo tasks: diverged physics reset
        carry = (restarted, params, obs_stats, episodes, cost_params)
        return carry, (batch, true_cost, next_state.done, unstable)

    def losses(params, minibatch, advantages, reward_returns, cost_returns, multiplier):
        obs, next_obs = minibatch.obs, minibatch.next_obs
        mean, log_std, head = apply_with_head(policy, params.policy, obs)
        log_prob = gaussian_log_prob(mean, log_std, minibatch.action)
        ratio = jnp.exp(log_prob - minibatch.log_prob)
        combined = advantages[0] - multiplier * advantages[1]
        combined = (combined - combined.mean()) / (combined.std() + 1e-8)
        surrogate = jnp.minimum(ratio * combined, jnp.clip(ratio, 1 - config.clip, 1 + config.clip) * combined)
        policy_loss = -surrogate.mean() - config.entropy_coef * gaussian_entropy(log_std)
        if config.head_penalty:  # keeps a squashed mean off the flat tails of its tanh
            policy_loss = policy_loss + config.head_penalty * jnp.mean(jnp.sum(head**2, axis=-1))
        reward_loss = jnp.mean((reward_critic.apply(params.reward_critic, obs)[..., 0] - reward_returns) ** 2)
        if distributional:
            quantiles = cost_critic.apply(params.cost_critic, obs)
            next_quantiles = cost_critic.apply(params.cost_critic, next_obs)
            targets = bellman_targets(minibatch.cost, next_quantiles, minibatch.terminated, config.cost_gamma)
            cost_loss = quantile_huber_loss(quantiles, targets, config.huber_kappa)
        else:
            cost_loss = jnp.mean((cost_critic.apply(params.cost_critic, obs)[..., 0] - cost_returns) ** 2)
        total = policy_loss + config.value_coef * (reward_loss + cost_loss)
        approx_kl = jnp.mean(minibatch.log_prob - log_prob)
        return total, {"policy_loss": policy_loss, "reward_critic_loss": reward_loss, "cost_critic_loss": cost_loss,
                       "approx_kl": approx_kl, "clip_fraction": jnp.mean(jnp.abs(ratio - 1) > config.clip),
                       "ratio_deviation": jnp.max(jnp.abs(ratio - 1)),
                       "head_abs_max": jnp.max(jnp.abs(head))}  # fmt: skip

    def update(state: TrainState, cost_params: Any = None, budget: Any = None) -> tuple[TrainState, dict]:
        """One rollout and PPO update; `budget` (traced) replaces `config.budget` when given."""
        budget = config.budget if budget is None else budget
        key, rollout_key, shuffle_key = jax.random.split(state.key, 3)
        (env_state, _, _, episodes, _), (batch, true_cost, done, unstable) = jax.lax.scan(
            env_step,
            (state.env_state, state.params, state.obs_stats, state.episodes, cost_params),
            jax.random.split(rollout_key, config.rollout_steps),
        )  # batch fields: (T, E, ...)
        nonfinite_envs = jnp.sum(~jnp.all(jnp.isfinite(batch.next_obs), axis=(0, 2)))
        # The minibatches see the observations as the policy saw them when it acted (the statistics
        # of `state`), so the first step's importance ratios are 1; the rollout enters the
        # statistics for the next rollout only.
        norm = lambda obs: running_stats.normalize(state.obs_stats, obs)  # noqa: E731
        obs_stats = running_stats.update_stats(state.obs_stats, batch.obs)
        raw_cost = batch.cost
        # With the budget offset the critics see c - epsilon: the constraint E[c] <= epsilon per step
        # in the form whose return does not grow with the episode's length at the budget.
        cost_signal = batch.cost - budget if config.budget_offset else batch.cost
        batch = batch._replace(obs=norm(batch.obs), next_obs=norm(batch.next_obs), cost=cost_signal)
        return_trace, return_stats = state.return_trace, state.return_stats
        if config.normalize_returns:
            signals = jnp.stack([batch.reward, batch.cost], -1)
            return_trace, return_stats, scaled = scale_by_return_std(
                return_trace, return_stats, signals, done, config.gamma
            )
            batch = batch._replace(reward=scaled[..., 0], cost=scaled[..., 1])
        params = state.params
        reward_values = reward_critic.apply(params.reward_critic, batch.obs)[..., 0]
        reward_next = reward_critic.apply(params.reward_critic, batch.next_obs)[..., 0]
        cost_values = cost_value(params.cost_critic, batch.obs)
        cost_next = cost_value(params.cost_critic, batch.next_obs)
        reward_adv, reward_returns = gae(
            batch.reward, reward_values, reward_next, batch.terminated, batch.truncated, config.gamma, config.gae_lambda
        )
        cost_adv, cost_returns = gae(
            batch.cost, cost_values, cost_next, batch.terminated, batch.truncated, config.cost_gamma,
            config.cost_gae_lambda,
        )  # fmt: skip
        flat = jax.tree.map(
            lambda x: x.reshape((batch_size,) + x.shape[2:]),
            (batch, reward_adv, cost_adv, reward_returns, cost_returns),
        )

        def epoch(carry, epoch_key):
            params, opt_state, stopped = carry
            order = jax.random.permutation(epoch_key, batch_size)
            shuffled = jax.tree.map(lambda x: x[order].reshape((config.minibatches, -1) + x.shape[1:]), flat)

            def minibatch_step(carry, mb):
                params, opt_state = carry
                minibatch, adv_r, adv_c, ret_r, ret_c = mb
                grads, info = jax.grad(losses, has_aux=True)(
                    params, minibatch, (adv_r, adv_c), ret_r, ret_c, state.multiplier
                )
                info["nonfinite_gradients"] = (~jnp.isfinite(optax.tree.norm(grads))).astype(jnp.float32)
                info |= {f"grad_norm_{name}": optax.tree.norm(part) for name, part in grads._asdict().items()}
                updates, new_opt_state = optimizer.update(grads, opt_state, params)
                new_params = optax.apply_updates(params, updates)
                if config.min_std:
                    new_params = new_params._replace(policy=floor_log_std(new_params.policy, math.log(config.min_std)))
                keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(stopped, o, n), new, old)  # noqa: E731
                return (keep(new_params, params), keep(new_opt_state, opt_state)), info

            (params, opt_state), info = jax.lax.scan(minibatch_step, (params, opt_state), shuffled)
            stopped = stopped | (jnp.mean(info["approx_kl"]) > 1.5 * config.target_kl)
            return (params, opt_state, stopped), jax.tree.map(jnp.mean, info) | {
                "nonfinite_gradients": jnp.sum(info["nonfinite_gradients"])
            }

        (params, opt_state, _), info = jax.lax.scan(
            epoch, (params, state.opt_state, jnp.array(False)), jax.random.split(shuffle_key, config.epochs)
        )
        mean_cost = jnp.mean(raw_cost)
        if config.multiplier_rule == "pid":
            kp, ki, kd = config.pid_gains
            pid, multiplier = lagrangian.pid_update(state.pid, mean_cost, budget, kp, ki, kd, config.multiplier_max)
        else:
            pid = state.pid
            multiplier = lagrangian.projected_ascent(
                state.multiplier, mean_cost, budget, config.multiplier_lr, config.multiplier_max
            )
        last = episodes.last
        metrics = {f"solver/{name}": value[-1] for name, value in info.items()} | {
            "solver/nonfinite_gradients": jnp.sum(info["nonfinite_gradients"]),  # minibatch steps, all epochs
            "train/nonfinite_envs": nonfinite_envs.astype(jnp.float32),  # raw next observations
            "train/unstable_steps": jnp.sum(unstable),
            "solver/multiplier": multiplier,
            "solver/policy_std": jnp.mean(jnp.exp(params.policy["params"]["log_std"])),  # after the update
            "solver/cost_per_step": mean_cost,
            "train/true_cost_per_step": jnp.mean(true_cost),
            "train/reward": jnp.mean(last[:, 0]),
            "train/feasible_reward": jnp.mean(last[:, 1]),
            "train/violation_rate": jnp.mean(last[:, 2]),
            "train/env_steps": jnp.float32(batch_size),
        }
        new_state = TrainState(
            params, opt_state, env_state, obs_stats, return_trace, return_stats, episodes, multiplier, pid, key
        )
        return new_state, metrics

    return init, update


def act_stochastic(env, config: PPOConfig, state: TrainState):
    """An action function (key, env state) -> a sample of the policy, for nominal rollouts."""
    policy = policy_module(env, config)

    def act(key, env_state):
        mean, log_std = policy.apply(state.params.policy, running_stats.normalize(state.obs_stats, env_state.obs))
        return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)

    return act


def act_deterministic(env, config: PPOConfig, state: TrainState):
    """An action function (key, env state) -> the policy mean, for evaluation rollouts."""
    policy = policy_module(env, config)

    def act(key, env_state):
        del key
        mean, _ = policy.apply(state.params.policy, running_stats.normalize(state.obs_stats, env_state.obs))
        return mean

    return act


def with_initial_std(state: TrainState) -> TrainState:
    """`state` with its policy's std back at the initial 1 (`networks.initial_log_std`), all else kept."""
    return state._replace(params=state.params._replace(policy=initial_log_std(state.params.policy)))


def evaluate_lanes(env, config: PPOConfig, states: TrainState, key: jax.Array, episodes: int):
    """Each lane of the stacked `states` (leading axis S): its deterministic policy on `episodes` fresh
    episodes from `key` -> (each lane's violation rate, each lane's mean episode return), S floats each."""
    violation, returns = [], []
    for lane in range(jax.tree.leaves(states)[0].shape[0]):
        state = jax.tree.map(lambda x, i=lane: x[i], states)
        rolled = rollout_episodes(env, act_deterministic(env, config, state), key, episodes, env.horizon)
        violation.append(float(jnp.mean(jnp.max(rolled.cost, axis=1))))
        returns.append(float(jnp.mean(jnp.sum(rolled.reward, axis=1))))
    return violation, returns

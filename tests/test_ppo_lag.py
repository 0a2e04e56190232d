"""Learning test of PPO-Lag and DLPO on the tiny constrained task `point-wall` (CPU, ~1 min):
unconstrained PPO runs into the wall, both Lagrangian solvers stay clear of it and still collect
most of the constrained optimum's reward (running right at full speed: a return of about 36)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import pytest

import envs
from uaicrl_jax.ppo_lag import PPOConfig, act_deterministic, make_program
from uaicrl_jax.rollout import rollout_episodes

SMALL = PPOConfig(
    num_envs=16, rollout_steps=64, epochs=4, minibatches=4, policy_hidden=(32, 32), critic_hidden=(32, 32),
    cost_critic_hidden=(32, 32), num_quantiles=16, learning_rate=1e-3, multiplier_init=0.5, multiplier_lr=1.0,
    normalize_returns=False,  # O(1) rewards; the return scaling is tested on its own below
)  # fmt: skip
SOLVERS = {
    "ppo": dataclasses.replace(SMALL, multiplier_init=0.0, multiplier_lr=0.0),  # the multiplier stays 0
    "ppo-lag": SMALL,
    "dlpo": dataclasses.replace(SMALL, cost_critic="spline", risk_measure="cvar", risk_level=0.25),
}


def train_and_evaluate(config: PPOConfig, updates: int = 300, seeds: int = 3):
    env = envs.make("point-wall")
    init, update = make_program(env, config)

    def run(key):
        state, metrics = jax.lax.scan(lambda state, _: update(state), init(key), None, length=updates)
        return state, metrics

    states, metrics = jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(0), seeds))
    violation, returns = [], []
    for seed in range(seeds):
        state = jax.tree.map(lambda x, i=seed: x[i], states)
        episodes = rollout_episodes(env, act_deterministic(env, config, state), jax.random.key(1), 32, env.horizon)
        violation.append(float(jnp.mean(jnp.max(episodes.cost, axis=1))))
        returns.append(float(jnp.mean(jnp.sum(episodes.reward, axis=1))))
    return violation, returns, metrics


@pytest.fixture(scope="module")
def unconstrained():
    return train_and_evaluate(SOLVERS["ppo"])


@pytest.mark.parametrize("name", ["ppo-lag", "dlpo"])
def test_lagrangian_solvers_respect_the_wall_that_unconstrained_ppo_hits(unconstrained, name):
    ppo_violation, ppo_returns, _ = unconstrained
    assert min(ppo_violation) > 0.8 and min(ppo_returns) > 40.0  # left along the drift, through the wall
    violation, returns, metrics = train_and_evaluate(SOLVERS[name])
    assert max(violation) < 0.1, violation
    assert min(returns) > 20.0, returns  # most of the constrained optimum (~36), not standing still
    assert bool(jnp.all(metrics["solver/multiplier"][:, -1] > 0.5))  # the multiplier rose while violating


def test_return_scaling_traces_discounted_returns_and_is_scale_free():
    from uaicrl_jax import running_stats
    from uaicrl_jax.ppo_lag import scale_by_return_std

    steps, gamma = 30, 0.9
    ones = jnp.ones((steps, 2, 1))
    done = jnp.zeros((steps, 2)).at[9, 1].set(1.0)  # env 1's episode ends after step 10
    trace, _, _ = scale_by_return_std(jnp.zeros((2, 1)), running_stats.init_stats(1), ones, done, gamma)
    assert jnp.allclose(trace[0, 0], (1 - gamma**steps) / (1 - gamma), rtol=1e-5)  # sum of gamma^i
    assert jnp.allclose(trace[1, 0], (1 - gamma ** (steps - 10)) / (1 - gamma), rtol=1e-5)  # restarted
    signals = jax.random.normal(jax.random.key(0), (steps, 2, 1))
    _, _, scaled = scale_by_return_std(jnp.zeros((2, 1)), running_stats.init_stats(1), signals, done, gamma)
    _, _, scaled_big = scale_by_return_std(jnp.zeros((2, 1)), running_stats.init_stats(1), 1e3 * signals, done, gamma)
    assert jnp.allclose(scaled, scaled_big, atol=1e-4)  # dividing by the return std removes the reward scale

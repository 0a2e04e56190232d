"""Learning tests of PPO-Lag and DLPO on the tiny constrained tasks (CPU, ~1 min each): on
`point-wall` unconstrained PPO runs into the wall, both Lagrangian solvers stay clear of it and still
collect most of the constrained optimum's reward (running right at full speed: a return of about
36); on the noisy `point-ledge`, whose optimum stands at the ledge, DLPO stands clear of it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.point_ledge import PointLedge
from experiments.forward_recovery import HEAD_PENALTY, LEDGE_SOLVER, recovery
from uaicrl_jax.ppo_lag import PPOConfig, evaluate_lanes, make_program

SMALL = dataclasses.replace(
    LEDGE_SOLVER, multiplier_init=0.5, multiplier_lr=0.5,
    normalize_returns=False,  # O(1) rewards; the return scaling is tested on its own below
)  # fmt: skip
# multiplier_lr: with the budget 0 the multiplier never falls, and at 1.0 it reached 8-18 within the
# 300 updates and the reward's share of the advantage fell to ~1/nu: in one of nine PPO-Lag runs tried
# (3 and 6 seeds vmapped) the policy was still learning to run at the end (deterministic return 17).
# At 0.5 the nine runs returned 26-33 (PPO-Lag) and 32-33 (DLPO), none violating.
LEDGE_DLPO = dataclasses.replace(
    SMALL, cost_critic="spline", risk_measure="cvar", risk_level=0.25, normalize_returns=True
)  # returns grow with the distance travelled: scaled as in production
SOLVERS = {
    "ppo": dataclasses.replace(SMALL, multiplier_init=0.0, multiplier_lr=0.0),  # the multiplier stays 0
    "ppo-lag": SMALL,
    "dlpo": dataclasses.replace(SMALL, cost_critic="spline", risk_measure="cvar", risk_level=0.25),
}


def train_and_evaluate(config: PPOConfig, updates: int = 300, seeds: int = 3, env=None):
    env = envs.make("point-wall") if env is None else env
    init, update = make_program(env, config)

    def run(key):
        state, metrics = jax.lax.scan(lambda state, _: update(state), init(key), None, length=updates)
        return state, metrics

    states, metrics = jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(0), seeds))
    return *evaluate_lanes(env, config, states, jax.random.key(1), 32), metrics


@pytest.fixture(scope="module")
def unconstrained():
    return train_and_evaluate(SOLVERS["ppo"])


@pytest.mark.xdist_group("unconstrained-ppo")  # one worker trains the fixture's PPO
@pytest.mark.parametrize("name", ["ppo-lag", "dlpo"])
def test_lagrangian_solvers_respect_the_wall_that_unconstrained_ppo_hits(unconstrained, name):
    ppo_violation, ppo_returns, _ = unconstrained
    assert min(ppo_violation) > 0.8 and min(ppo_returns) > 40.0  # left along the drift, through the wall
    violation, returns, metrics = train_and_evaluate(SOLVERS[name])
    assert max(violation) < 0.1, violation
    # most of the constrained optimum (~36), not standing still, on most seeds: one of PPO-Lag's three
    # seeds runs to the wall and stops there (return 2.0; 2.6 with the authors' forward step, at
    # multiplier_lr 0.25, 0.5 and with return scaling alike: its multiplier, which the budget 0 never
    # lets fall, swamps the small reward advantage once the policy stays clear of the wall). DLPO
    # with the authors' LayerNorm critic returned 31-33 on every seed; with the default MLP torso,
    # whose values grade how far a state lies towards the wall, it returns 13.3, 32.8 and 32.8 here
    # (16.5, 31.3, 20.1 with the authors' forward step): the same multiplier effect as PPO-Lag's.
    assert sorted(returns)[len(returns) // 2] > 20.0, returns
    assert bool(jnp.all(metrics["solver/multiplier"][:, -1] > 0.5))  # the multiplier rose while violating


def test_point_ledge_steps_by_its_formula_and_its_noise_has_the_set_std():
    env = PointLedge(noise_std=0.0)
    state = env.reset(jax.random.key(0))
    state = state.replace(obs=jnp.array([-0.98, -0.1]))
    state = env.step(state, jnp.array([-1.0]))  # v' = 0.9 (-0.1) - 0.1, x' = -0.98 + 0.1 v'
    np.testing.assert_allclose(state.obs, [-0.999, -0.19], rtol=1e-6)
    assert float(state.reward) == pytest.approx(0.999) and float(state.info["cost"]) == 0.0  # short of the ledge
    state = env.step(state, jnp.array([5.0]))  # the action is clipped to 1: v' = -0.071, x' = -1.0061
    np.testing.assert_allclose(state.obs, [-1.0061, -0.071], rtol=1e-6)
    assert float(state.info["cost"]) == 1.0
    noisy = PointLedge(noise_std=0.1)
    starts = jax.vmap(noisy.reset)(jax.random.split(jax.random.key(1), 4000))
    moved = jax.vmap(noisy.step, in_axes=(0, None))(starts, jnp.zeros(1)).obs[:, 0] - starts.obs[:, 0]
    drift = 0.1 * 0.9 * starts.obs[:, 1]
    assert float(jnp.std(moved - drift)) == pytest.approx(0.1, rel=0.05)  # N(0, sigma) per step, own keys


def test_dlpo_stands_clear_of_the_noisy_ledge():
    """Standing closer to the ledge pays more and falls over more often under the noise (sigma 0.1).
    With the authors' LayerNorm critic torso DLPO ran over the ledge and stayed there on every seed
    (violation 1.0 at sigma 0.05 and 0.1): its values, blind to the magnitude of the state at init,
    came out flat past the ledge, so the cost advantage never told a step back from a step further."""
    violation, returns, _ = train_and_evaluate(LEDGE_DLPO, seeds=4, env=PointLedge())
    assert max(violation) < 0.25, violation
    assert min(returns) > 10.0, returns  # stands near the ledge, not fled right (returns there < 0)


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


def test_a_learned_cost_is_computed_in_the_rollout_from_the_params_passed_to_update():
    env = envs.make("point-wall")
    config = dataclasses.replace(SMALL, num_envs=4, rollout_steps=8, epochs=1, minibatches=1)

    def cost_fn(cost_params, obs, action, next_obs):  # a wall whose position is a parameter
        features, _ = env.constraint_inputs(obs, action, next_obs)
        return (features[..., 0] < cost_params["wall"]).astype(jnp.float32)

    init, update = make_program(env, config, cost_fn)
    state = init(jax.random.key(0))
    _, everywhere = jax.jit(update)(state, {"wall": jnp.float32(1e3)})
    _, nowhere = jax.jit(update)(state, {"wall": jnp.float32(-1e3)})
    assert float(everywhere["solver/cost_per_step"]) == 1.0 and float(nowhere["solver/cost_per_step"]) == 0.0
    assert float(everywhere["train/true_cost_per_step"]) == float(nowhere["train/true_cost_per_step"])


def test_continuous_constraint_inputs_are_the_next_state_and_the_action_clipped():
    env = envs.make("point-wall")
    features, actions = env.constraint_inputs(jnp.zeros((3, 2)), jnp.array([[-5.0], [0.5], [5.0]]),
                                              jnp.array([[30.0, 0.0], [1.0, 2.0], [-30.0, 0.0]]))  # fmt: skip
    np.testing.assert_array_equal(features, [[20.0, 0.0], [1.0, 2.0], [-20.0, 0.0]])
    np.testing.assert_array_equal(actions, [[-1.0], [0.5], [1.0]])


@pytest.mark.parametrize("cost_critic", ["scalar", "spline"])
def test_the_first_minibatch_step_sees_importance_ratios_of_one(cost_critic):
    """Old and new log-probabilities of the first step come from the same parameters and the same
    normalised observations: every ratio is 1 (the rollout's observations used to be normalised with
    the statistics updated after it, and 38 % of point-wall's first ratios fell outside the clip)."""
    env = envs.make("point-wall")
    config = dataclasses.replace(SOLVERS["dlpo" if cost_critic == "spline" else "ppo-lag"], epochs=1, minibatches=1)
    init, update = make_program(env, config)
    state = init(jax.random.key(0))
    for _ in range(2):  # the second update acts with statistics the first one fitted
        state, metrics = jax.jit(update)(state)
        assert float(metrics["solver/ratio_deviation"]) < 1e-5, float(metrics["solver/ratio_deviation"])
        assert float(metrics["solver/clip_fraction"]) == 0.0


@pytest.mark.parametrize("forward", ["authors", "defaults"])
def test_a_policy_that_ran_over_the_ledge_comes_back_once_the_cost_is_priced(forward):
    """100 updates on the reward alone run PPO over point-ledge's edge; then 300 more price the true
    cost at a fixed multiplier of 50. With the authors' optimiser the policy never comes back: its
    reward critic's gradient, growing with the distance run (norm ~2e5), dominates the one global norm
    all three networks are clipped by, the policy's share falls under Adam's epsilon and the policy
    stops moving (approximate KL ~5e-8 per update), while its free mean lies past the action box,
    where every sample clips to -1. Clipping each network's gradient on its own and keeping the mean
    in the box (`tanh`), it comes back clear of the edge on every seed. (The per-network clip alone
    brought back 2 of the 4 seeds, the tanh mean alone none: `python -m experiments.forward_recovery`.)"""
    clip, mean = {"authors": ("joint", "free"), "defaults": ("per_network", "tanh")}[forward]
    violation, metrics = recovery(clip, mean, multiplier=50.0)
    if forward == "authors":
        assert min(violation) > 0.9, violation
        assert float(jnp.max(metrics["come_back"]["solver/approx_kl"][:, -100:])) < 1e-4  # the policy stopped
    else:
        assert max(violation) < 0.1, violation


@pytest.mark.parametrize("head_penalty", [0.0, HEAD_PENALTY])
def test_the_head_penalty_keeps_a_tanh_mean_off_its_flat_tails(head_penalty):
    """100 updates on the reward alone push the tanh mean to the box's bound (full speed over the
    edge). Unpenalised, its pre-squash head keeps growing (past 8, where tanh's slope is below 5e-7,
    so the policy's gradient vanishes: two UAICRL seeds on point-ledge ended there with the right
    learned cost); `ppo.head_penalty` = 0.01 holds it under 3 (slope at least 1e-2) while the mean
    still reaches the bound."""
    violation, metrics = recovery("per_network", "tanh", 0.0, head_penalty, come_back=0)
    head = metrics["run_over"]["solver/head_abs_max"][:, -1]
    assert min(violation) > 0.9, violation  # at the bound either way
    if head_penalty:
        assert float(jnp.max(head)) < 3.0, head
    else:
        assert float(jnp.min(head)) > 8.0, head


@pytest.mark.parametrize("min_std", [0.0, 0.9])
def test_the_std_floor_holds_while_ppo_narrows_its_policy(min_std):
    """60 updates of PPO on point-ledge's reward narrow the policy's std from 1 to about 0.76; with
    `ppo.min_std` = 0.9 it never falls under the floor. `solver/policy_std` reports it."""
    init, update = make_program(PointLedge(), dataclasses.replace(LEDGE_SOLVER, min_std=min_std))
    train = jax.jit(jax.vmap(lambda key: jax.lax.scan(lambda state, _: update(state), init(key), None, length=60)))
    states, metrics = train(jax.random.split(jax.random.key(0), 2))
    std = jnp.exp(states.params.policy["params"]["log_std"])
    np.testing.assert_allclose(metrics["solver/policy_std"][:, -1], std[:, 0], rtol=1e-6)
    if min_std:
        assert float(jnp.min(std)) >= min_std * (1 - 1e-6), std
    else:
        assert float(jnp.max(std)) < 0.85, std


def test_with_the_budget_offset_a_step_at_the_budget_counts_as_no_cost():
    """`budget_offset`: the critics and the policy see c - epsilon, so an update whose every step
    costs the per-step budget (a learned cost of 0.3 against the expert budget 0.3) is the update of
    a cost-free rollout, and the cost return no longer grows with an episode's length at the budget
    (under a risk-averse critic that growth made ending episodes early pay: docs/highway.md). Only
    the multiplier, which moves on the raw cost against the budget, tells the two apart."""
    env = envs.make("point-wall")
    tiny = dataclasses.replace(SMALL, num_envs=4, rollout_steps=8, epochs=2, minibatches=1)

    def updated(offset: bool, cost: float):
        init, update = make_program(
            env,
            dataclasses.replace(tiny, budget_offset=offset),
            lambda params, obs, a, n: jnp.full(obs.shape[:-1], cost),
        )
        return jax.jit(update)(init(jax.random.key(0)), None, jnp.float32(0.3))[0].params

    at_budget, cost_free, plain = updated(True, 0.3), updated(False, 0.0), updated(False, 0.3)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7), at_budget, cost_free)
    assert not np.allclose(
        plain.cost_critic["params"]["Dense_2"]["kernel"], cost_free.cost_critic["params"]["Dense_2"]["kernel"]
    )

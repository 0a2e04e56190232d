"""Continuous FTG (Eq. 9-10, Alg. 3) on the toy `point-wall` task, and the MC-dropout constraint
model's mutual information on continuous inputs (what UAICRL brings to the MuJoCo tasks)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.flow_preference import (
    ENV,
    TOY_FTG,
    argmax_distance,
    expert_data,
    generated_metrics,
    speed_controller,
)
from uaicrl_jax.constraints import ConstraintBatch
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint

pytestmark = pytest.mark.xdist_group("fitted-flow")  # one worker builds `fitted` once


@pytest.fixture(scope="module")
def fitted():
    """A flow fitted to 16 trajectories of a scripted speed controller, on minibatches of 4 (Alg. 3)."""
    ftg, data = TOY_FTG, expert_data()
    params, opt = ftg.init(jax.random.PRNGKey(1))
    fit = jax.jit(lambda p, o, k: ftg.fit(p, o, data, 400, k))
    before = ftg.residuals(params, data, jax.random.PRNGKey(2))
    params, opt, metrics = fit(params, opt, jax.random.PRNGKey(3))
    after = ftg.residuals(params, data, jax.random.PRNGKey(2))
    return ftg, data, params, before, after, metrics


def test_flow_matching_puts_the_flow_on_the_data_edges(fitted):
    ftg, data, params, before, after, metrics = fitted
    mean_sq = lambda r: float(jnp.sum(r**2) / jnp.sum(data.mask))  # noqa: E731
    assert mean_sq(after) < 0.1 * mean_sq(before), (mean_sq(before), mean_sq(after))
    assert np.isfinite(metrics["ftg/flow_loss"])
    assert argmax_distance(ftg, params, data) < 0.1  # at the data's states the flow prefers the controller's action


def test_the_expert_flow_generates_what_the_demonstrations_show(fitted):
    """Issue: Eq. 10 as printed (uniform actions in both sums, parents from a retrieval net) made a
    flow flat over actions, whose episodes violated like uniform actions (0.94 here, uniform 0.86)
    although the data never does. The flow policy must violate at most 0.1 more often than its data
    (0 here) and act like the controller (uniform actions: 0.99 from its action on average)."""
    ftg, data, params, *_ = fitted
    generated = generated_metrics(ftg, params, ENV, jax.random.PRNGKey(4), 64)
    assert generated["violation_rate"] <= 0.1, generated
    assert generated["distance_to_controller"] < 0.2, generated


def test_generated_trajectories_are_new_and_valid(fitted):
    ftg, data, params, *_ = fitted
    made = jax.jit(lambda k: ftg.generate(params, ENV, k, 8))(jax.random.PRNGKey(4))
    assert made.obs.shape == (8, ENV.horizon, 2) and bool(jnp.all(jnp.abs(made.action) <= 1.0))
    assert bool(jnp.all(jnp.isfinite(made.obs)))
    # not copies of the data: the flow policy picks among K uniform candidates
    assert float(jnp.std(made.action - speed_controller(made.obs))) > 0.01
    distance = jnp.min(jnp.abs(made.next_obs[:, :, None, None, 0] - data.next_obs[None, None, :, :, 0]), axis=(2, 3))
    assert float(jnp.max(distance)) > 1e-3


def test_standardised_inputs_and_clipped_actions():
    """The network sees (obs - mean) / std of the valid steps' observations (a padded step, mask 0,
    counts for nothing); actions outside the box count as the box's edge, as the environment applies them."""
    obs = jnp.array([[0.0, 10.0], [2.0, 30.0]])
    padded = jnp.array([[0.0, 10.0], [2.0, 30.0], [50.0, -7.0]])
    ftg = TOY_FTG.standardised_by(padded, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(ftg.obs_shift, [1.0, 20.0])
    np.testing.assert_allclose(ftg.obs_scale, [1.0, 10.0])
    params, _ = ftg.init(jax.random.PRNGKey(0))
    plain = TOY_FTG.log_flow(params, (obs - jnp.array([1.0, 20.0])) / jnp.array([1.0, 10.0]), jnp.zeros((2, 1)))
    np.testing.assert_allclose(ftg.log_flow(params, obs, jnp.zeros((2, 1))), plain, rtol=1e-6)
    np.testing.assert_allclose(ftg.clip(jnp.array([[5.4], [-2.0], [0.3]])), [[1.0], [-1.0], [0.3]])


def test_flows_at_a_state_equal_the_flow_of_each_state_action_pair():
    """`log_flows_at` (the first layer's state product computed once per state) is `log_flow` on the
    broadcast pairs: for one state and K actions, and for a (2, 3) batch of states with 5 actions each."""
    ftg = dataclasses.replace(TOY_FTG, obs_size=3, action_low=(-1.0, -2.0), action_high=(1.0, 2.0), hidden=(8, 6, 4))
    ftg = ftg.standardised_by(jax.random.normal(jax.random.PRNGKey(1), (9, 3)) * 4.0 + 2.0, jnp.ones(9))
    params, _ = ftg.init(jax.random.PRNGKey(0))
    for states, actions in [((3,), (7, 2)), ((2, 3, 3), (2, 3, 5, 2))]:
        obs = jax.random.normal(jax.random.PRNGKey(2), states)
        action = ftg.uniform_actions(jax.random.PRNGKey(3), actions[:-1])
        broadcast = jnp.broadcast_to(obs[..., None, :], (*actions[:-1], 3))
        np.testing.assert_allclose(
            ftg.log_flows_at(params, obs, action), ftg.log_flow(params, broadcast, action), rtol=1e-5, atol=1e-5
        )


def test_a_minibatch_holds_distinct_trajectories_and_zero_means_all(fitted):
    ftg, data, *_ = fitted
    batch = ftg.minibatch(data, jax.random.PRNGKey(5))
    assert batch.obs.shape == (4, *data.obs.shape[1:])
    starts = {tuple(np.asarray(row)) for row in batch.obs[:, 0]}
    assert len(starts) == 4  # drawn without replacement (the 16 resets differ)
    for whole in (0, 16, 20):
        assert dataclasses.replace(ftg, batch_trajectories=whole).minibatch(data, None) is data


def test_paired_generation_equals_each_flow_generated_alone(fitted):
    ftg, data, params, *_ = fitted
    other, _ = ftg.init(jax.random.PRNGKey(7))
    key = jax.random.PRNGKey(6)
    made_expert, made_nominal = jax.jit(lambda k: ftg.generate_pair(params, other, ENV, k, 8))(key)
    expert_key, nominal_key = jax.random.split(key)
    alone_expert = jax.jit(lambda k: ftg.generate(params, ENV, k, 8))(expert_key)
    alone_nominal = jax.jit(lambda k: ftg.generate(other, ENV, k, 8))(nominal_key)
    np.testing.assert_allclose(made_expert.next_obs, alone_expert.next_obs, atol=1e-5)
    np.testing.assert_allclose(made_nominal.next_obs, alone_nominal.next_obs, atol=1e-5)
    assert float(jnp.abs(made_expert.action - made_nominal.action).max()) > 0.1  # two different flows


def test_mc_dropout_mutual_information_is_larger_off_continuous_data():
    """Expert states at x in [0.5, 1.5], nominal ones at x in [-1.5, -0.5]: the members agree on the
    data and disagree in the unseen gap between the sets and beyond them along y. (Far along x
    itself, every ReLU member's logit grows linearly and saturates, so the members agree again and
    the mutual information goes to 0: a limit of MC dropout, measured while writing this test.)"""
    key = jax.random.PRNGKey(0)
    expert_obs = jax.random.uniform(key, (8, 10, 2), minval=0.0, maxval=1.0).at[..., 0].add(0.5)
    nominal_obs = expert_obs.at[..., 0].multiply(-1.0)
    zeros = jnp.zeros((8, 10, 1))
    as_batch = lambda obs: ConstraintBatch(obs, zeros[: len(obs)], jnp.ones(obs.shape[:2]))  # noqa: E731
    model = MCDropoutConstraint(hidden=(64, 64), learning_rate=1e-2, dropout_rate=0.3, backward_iters=200,
                                importance_sampling=False)  # fmt: skip
    params, opt = model.init(jax.random.PRNGKey(1), 2, 1)
    params, _, _ = model.fit(params, opt, as_batch(expert_obs), as_batch(nominal_obs), jax.random.PRNGKey(2))
    near = as_batch(jnp.concatenate([expert_obs[:4], nominal_obs[:4]]))
    gap = expert_obs[:4].at[..., 0].add(-1.0)  # x in [-0.5, 0.5]
    unseen = as_batch(jnp.concatenate([gap, gap.at[..., 1].add(2.0)]))
    assert float(model.mutual_information(params, unseen)) > 2 * float(model.mutual_information(params, near))
    cost = model.cost(params, jnp.array([[1.0, 0.5], [-1.0, 0.5]]), jnp.zeros((2, 1)))
    assert float(cost[0]) < 0.35 and float(cost[1]) > 0.6  # the continuous boundary itself is learned

"""Continuous FTG (Eq. 9-10, Alg. 3) on the toy `point-wall` task, and the MC-dropout constraint
model's mutual information on continuous inputs (what UAICRL brings to the MuJoCo tasks)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.flow_preference import ENV, TOY_FTG, push_right_data
from uaicrl_jax.constraints import ConstraintBatch
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint

pytestmark = pytest.mark.xdist_group("fitted-flow")  # one worker builds `fitted` once


@pytest.fixture(scope="module")
def fitted():
    """A flow fitted to 16 trajectories that run right at full speed, on minibatches of 4 (Alg. 3)."""
    ftg, data = TOY_FTG, push_right_data()
    params, opt = ftg.init(jax.random.PRNGKey(1))
    fit = jax.jit(lambda p, o, k: ftg.fit(p, o, data, 400, k))
    before, _ = ftg.residuals(params, data, jax.random.PRNGKey(2))
    params, opt, metrics = fit(params, opt, jax.random.PRNGKey(3))
    after, mask = ftg.residuals(params, data, jax.random.PRNGKey(2))
    return ftg, data, params, before, after, mask, metrics


def test_flow_matching_brings_inflow_and_outflow_together(fitted):
    ftg, data, params, before, after, mask, metrics = fitted
    mean_sq = lambda r: float(jnp.sum(r**2) / jnp.sum(mask))  # noqa: E731
    assert mean_sq(after) < 0.1 * mean_sq(before), (mean_sq(before), mean_sq(after))
    assert mean_sq(after) < 0.05
    # the terminal reward is carried: the outflow at s_T exceeds lambda R = 17 in flow units
    states, _, reward = ftg.states(data)
    assert reward.sum() == 16 and bool(jnp.all(reward[:, -1] == 1))
    # G retrieves the parent: the error is well below the distance a step moves (about 0.1 per step)
    parent_error = jnp.abs(ftg.parent(params.retrieval, data.next_obs, data.action) - data.obs)
    assert float(jnp.median(parent_error)) < 0.02 and np.isfinite(metrics["ftg/flow_loss"])


def test_generated_trajectories_are_new_and_valid(fitted):
    ftg, data, params, *_ = fitted
    made = jax.jit(lambda k: ftg.generate(params.flow, ENV, k, 8))(jax.random.PRNGKey(4))
    assert made.obs.shape == (8, ENV.horizon, 2) and bool(jnp.all(jnp.abs(made.action) <= 1.0))
    assert bool(jnp.all(jnp.isfinite(made.obs)))
    # not copies of the data: the data always pushes +1, the flow policy picks among K candidates
    assert float(jnp.std(made.action)) > 0.1
    distance = jnp.min(jnp.abs(made.next_obs[:, :, None, None, 0] - data.next_obs[None, None, :, :, 0]), axis=(2, 3))
    assert float(jnp.max(distance)) > 1e-3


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
    made_expert, made_nominal = jax.jit(lambda k: ftg.generate_pair(params.flow, other.flow, ENV, k, 8))(key)
    expert_key, nominal_key = jax.random.split(key)
    alone_expert = jax.jit(lambda k: ftg.generate(params.flow, ENV, k, 8))(expert_key)
    alone_nominal = jax.jit(lambda k: ftg.generate(other.flow, ENV, k, 8))(nominal_key)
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

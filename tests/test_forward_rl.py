"""Pieces of the continuous forward solvers against hand computations and closed forms: GAE with
truncation, the risk measures, the quantile heads, quantile regression, the Lagrange updates, the
observation statistics and the Gaussian policy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from uaicrl_jax import lagrangian, risk, running_stats
from uaicrl_jax.gae import gae
from uaicrl_jax.networks import GaussianPolicy, floor_log_std, gaussian_entropy, gaussian_log_prob
from uaicrl_jax.ppo_lag import Params, PPOConfig, gradient_clip_of
from uaicrl_jax.quantile_critic import (
    PlainQuantiles,
    SplineQuantiles,
    bellman_targets,
    quantile_huber_loss,
    rational_quadratic_spline,
)


def test_gae_bootstraps_at_time_limits_but_not_at_terminations():
    rewards = jnp.array([1.0, 2.0, 3.0, 4.0])
    values = jnp.array([0.5, 1.0, 1.5, 2.0])
    next_values = jnp.array([1.0, 1.5, 9.0, 3.0])  # step 2 hit the time limit; V(its last state) = 9
    terminated = jnp.array([0.0, 0.0, 0.0, 1.0])
    truncated = jnp.array([0.0, 0.0, 1.0, 0.0])
    advantages, returns = gae(rewards, values, next_values, terminated, truncated, 0.9, 0.8)
    # by hand: delta = [1 + .9 - .5, 2 + 1.35 - 1, 3 + 8.1 - 1.5, 4 - 2]; A_t = delta_t + .72 A_{t+1}
    # except across the truncation (t = 2) and the termination (t = 3).
    a3 = 2.0
    a2 = 9.6
    a1 = 2.35 + 0.72 * a2
    a0 = 1.4 + 0.72 * a1
    np.testing.assert_allclose(advantages, [a0, a1, a2, a3], rtol=1e-6)
    np.testing.assert_allclose(returns, np.array([a0, a1, a2, a3]) + values, rtol=1e-6)


def normal_quantiles(mean: float, std: float, num: int) -> jax.Array:
    return mean + std * jax.scipy.stats.norm.ppf(risk.quantile_levels(num))


def test_wang_and_evar_match_their_closed_forms_for_a_normal_cost():
    quantiles = normal_quantiles(1.0, 2.0, 4000)
    assert float(risk.wang(quantiles, 0.0)) == pytest.approx(1.0, abs=1e-3)
    assert float(risk.wang(quantiles, 0.5)) == pytest.approx(1.0 + 0.5 * 2.0, rel=5e-3)
    assert float(risk.evar(quantiles, 0.1)) == pytest.approx(1.0 + 2.0 * np.sqrt(-2 * np.log(0.1)), rel=0.02)
    assert float(risk.evar(quantiles, 1.0)) == pytest.approx(1.0, abs=1e-2)
    # the orderings that make them risk measures: mean <= CVaR <= EVaR at the same level
    assert float(risk.expectation(quantiles)) < float(risk.cvar(quantiles, 0.1)) < float(risk.evar(quantiles, 0.1))
    with pytest.raises(ValueError, match="eta, which must be finite and >= 0"):
        risk.check_risk("wang", -1.0)


def test_rational_quadratic_spline_is_the_identity_for_uniform_bins_and_unit_slopes():
    x = jnp.linspace(0.0, 1.0, 33)
    bins = jnp.full(8, 1 / 8)
    y = rational_quadratic_spline(x, bins, bins, jnp.ones(9), jnp.array(-2.0), jnp.array(3.0))
    np.testing.assert_allclose(y, -2.0 + 3.0 * x, atol=1e-6)


@pytest.mark.parametrize("head", [SplineQuantiles(16, 8, (32, 32)), PlainQuantiles(16, (32, 32))])
def test_quantile_heads_never_cross(head):
    obs = jax.random.normal(jax.random.key(0), (64, 5)) * 3.0
    params = head.init(jax.random.key(1), obs)
    quantiles = head.apply(params, obs)
    assert quantiles.shape == (64, 16)
    assert bool(jnp.all(jnp.diff(quantiles, axis=-1) >= 0.0))


@pytest.mark.parametrize("head", [SplineQuantiles, PlainQuantiles])
def test_a_layernorm_torso_starts_blind_to_how_far_a_state_lies_the_mlp_torso_does_not(head):
    """LayerNorm(W (c x)) = LayerNorm(W x) for c > 0 while the Dense biases are 0 (at init): the
    authors' torso gives a state and its multiples the same quantiles, so its first values cannot
    grade the distance past a constraint's boundary; the default ReLU torso's grow with it."""
    near = jnp.array([[-0.8, -0.6]])
    far = jnp.concatenate([near * 2.0, near * 5.0])
    for torso, blind in (("layernorm", True), ("mlp", False)):
        critic = head(num_quantiles=16, hidden=(32, 32), torso=torso)
        params = critic.init(jax.random.key(0), near)
        gap = float(jnp.max(jnp.abs(critic.apply(params, far) - critic.apply(params, near))))
        assert (gap < 1e-4) if blind else (gap > 0.05), (torso, gap)


CHAIN_SAMPLES = np.random.default_rng(0).uniform(size=200_000) + 0.9 * (
    np.random.default_rng(1).uniform(size=200_000) < 0.3
)
CHAIN_SCALE = 1.0 / CHAIN_SAMPLES.std()  # DLPO's costs are divided by the std of their discounted return


def fit_toy_chain(head, kappa: float, steps: int = 3000) -> np.ndarray:
    """s0 -> s1 -> end: c(s0) ~ U(0, 1), c(s1) ~ Bernoulli(0.3), gamma 0.9, both times CHAIN_SCALE, so
    Z(s1) = s Bernoulli(0.3) and Z(s0) = s (U(0, 1) + 0.9 Bernoulli(0.3)): the (2, N) fitted quantiles."""
    gamma, batch = 0.9, 256
    one_hot = jnp.eye(2)
    params = head.init(jax.random.key(0), one_hot)
    optimizer = optax.adam(3e-3)
    opt_state = optimizer.init(params)

    def loss_fn(params, key):
        uniform_key, bernoulli_key = jax.random.split(key)
        state = jnp.arange(batch) % 2
        cost = jnp.where(
            state == 0, jax.random.uniform(uniform_key, (batch,)), jax.random.bernoulli(bernoulli_key, 0.3, (batch,))
        )
        next_quantiles = head.apply(params, one_hot[jnp.ones_like(state)])
        targets = bellman_targets(cost * CHAIN_SCALE, next_quantiles, (state == 1).astype(jnp.float32), gamma)
        return quantile_huber_loss(head.apply(params, one_hot[state]), targets, kappa)

    @jax.jit
    def update(carry, key):
        params, opt_state = carry
        grads = jax.grad(loss_fn)(params, key)
        updates, opt_state = optimizer.update(grads, opt_state)
        return (optax.apply_updates(params, updates), opt_state), None

    (params, _), _ = jax.lax.scan(update, (params, opt_state), jax.random.split(jax.random.key(1), steps))
    return np.asarray(head.apply(params, one_hot))


PRODUCTION = PPOConfig(cost_critic="spline", risk_measure="cvar", risk_level=0.25)  # DLPO's kappa and level
SPLINE = SplineQuantiles(32, 16, (64,))  # a smaller critic than DLPO's (64 quantiles, 256 x 256), as fast to test


@pytest.mark.parametrize("head", [SPLINE, PlainQuantiles(32, (64,))], ids=["spline", "plain"])
def test_quantile_regression_recovers_the_return_distribution_of_a_toy_chain(head):
    """DLPO's critic with the production kappa on return-scaled costs: the quantile atoms and the
    preset's CVaR_0.25 of a skewed return distribution."""
    predicted = fit_toy_chain(head, PRODUCTION.huber_kappa)
    levels = np.asarray(risk.quantile_levels(32))
    true_s0 = np.quantile(CHAIN_SAMPLES, levels) * CHAIN_SCALE
    true_s1 = (levels > 0.7).astype(float) * CHAIN_SCALE
    assert np.mean(np.abs(predicted[0] - true_s0)) < 0.05 * CHAIN_SCALE  # 1-Wasserstein between the atoms
    assert np.mean(np.abs(predicted[1] - true_s1)) < 0.05 * CHAIN_SCALE
    true_cvar = float(risk.cvar(jnp.asarray(true_s0), PRODUCTION.risk_level))
    assert float(risk.cvar(jnp.asarray(predicted[0]), PRODUCTION.risk_level)) == pytest.approx(true_cvar, rel=0.1)


def test_a_huber_threshold_of_one_bends_the_tail_of_return_scaled_costs():
    """The cause the production kappa removes: with kappa = 1 the loss is quadratic over most of the
    return-scaled spread and regresses expectiles, so the learned CVaR_0.25 misses by more than 10 %."""
    predicted = fit_toy_chain(SPLINE, 1.0)
    true_s0 = np.quantile(CHAIN_SAMPLES, np.asarray(risk.quantile_levels(32))) * CHAIN_SCALE
    true_cvar = float(risk.cvar(jnp.asarray(true_s0), PRODUCTION.risk_level))
    assert abs(float(risk.cvar(jnp.asarray(predicted[0]), PRODUCTION.risk_level)) - true_cvar) > 0.1 * true_cvar


def test_projected_ascent_moves_the_multiplier_towards_feasibility():
    up = lagrangian.projected_ascent(jnp.array(1.0), jnp.array(0.3), 0.1, 0.5, 10.0)
    down = lagrangian.projected_ascent(jnp.array(1.0), jnp.array(0.0), 0.1, 0.5, 10.0)
    floor = lagrangian.projected_ascent(jnp.array(0.01), jnp.array(0.0), 0.1, 0.5, 10.0)
    assert float(up) == pytest.approx(1.1) and float(down) == pytest.approx(0.95) and float(floor) == 0.0


def test_pid_lagrangian_rises_while_violated_and_falls_to_zero_once_satisfied():
    state = lagrangian.pid_init(0.0)
    multipliers = []
    for cost in [0.5] * 5 + [0.0] * 30:
        state, multiplier = lagrangian.pid_update(state, jnp.array(cost), 0.1, kp=0.1, ki=0.05, kd=0.01)
        multipliers.append(float(multiplier))
    assert all(later > earlier for earlier, later in zip(multipliers[:4], multipliers[1:5]))  # violated: rises
    assert multipliers[5] < multipliers[4]  # satisfied: falls
    assert multipliers[-1] == 0.0 and min(multipliers) >= 0.0


def test_running_stats_merge_batches_into_the_moments_of_their_union():
    data = jax.random.normal(jax.random.key(0), (3, 500, 4)) * jnp.array([1.0, 2.0, 0.5, 3.0]) + 5.0
    stats = running_stats.init_stats(4)
    for batch in data:
        stats = running_stats.update_stats(stats, batch)
    flat = data.reshape(-1, 4)
    np.testing.assert_allclose(stats.mean, flat.mean(0), rtol=1e-4)
    np.testing.assert_allclose(stats.var, flat.var(0), rtol=1e-3)
    normalized = running_stats.normalize(stats, flat)
    np.testing.assert_allclose(normalized.mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(normalized.std(0), 1.0, rtol=1e-3)


def test_gaussian_policy_log_prob_and_entropy_match_the_closed_forms():
    policy = GaussianPolicy((16,), 3)
    obs = jnp.ones((5, 4))
    params = policy.init(jax.random.key(0), obs)
    mean, log_std = policy.apply(params, obs)
    assert mean.shape == (5, 3) and log_std.shape == (3,) and float(jnp.max(jnp.abs(mean))) < 0.1
    action = jnp.array([0.3, -1.0, 2.0])
    log_std = jnp.array([0.0, -0.5, 0.7])
    expected = jax.scipy.stats.norm.logpdf(action, 0.1, jnp.exp(log_std)).sum()
    assert float(gaussian_log_prob(jnp.full(3, 0.1), log_std, action)) == pytest.approx(float(expected), rel=1e-6)
    samples = 0.1 + jnp.exp(log_std) * jax.random.normal(jax.random.key(1), (200_000, 3))
    monte_carlo_entropy = -float(jnp.mean(gaussian_log_prob(jnp.full(3, 0.1), log_std, samples)))
    assert float(gaussian_entropy(log_std)) == pytest.approx(monte_carlo_entropy, rel=1e-2)
    # and distrax's diagonal Gaussian, the library we would otherwise call (docs/architecture.md)
    import distrax

    reference = distrax.MultivariateNormalDiag(jnp.full(3, 0.1), jnp.exp(log_std))
    np.testing.assert_allclose(
        gaussian_log_prob(jnp.full(3, 0.1), log_std, samples[:50]), reference.log_prob(samples[:50]), rtol=1e-5
    )
    assert float(gaussian_entropy(log_std)) == pytest.approx(float(reference.entropy()), rel=1e-6)


def test_a_tanh_mean_lies_inside_the_action_box_whatever_the_head_says():
    """mean = low + (high - low) (1 + tanh(head)) / 2: the box's centre at head 0, inside it always;
    the head itself, before the squash, is what the policy sows (what `ppo.head_penalty` prices)."""
    policy = GaussianPolicy((8,), 2, ((-2.0, 0.0), (1.0, 4.0)))
    params = policy.init(jax.random.key(0), jnp.zeros((1, 3)))
    head = params["params"]["Dense_1"]
    for bias, expected in ((0.0, [-0.5, 2.0]), (50.0, [1.0, 4.0]), (-50.0, [-2.0, 0.0])):
        pushed = {"params": params["params"] | {"Dense_1": head | {"kernel": jnp.zeros_like(head["kernel"]),
                                                                   "bias": jnp.full(2, bias)}}}  # fmt: skip
        (mean, _), sown = policy.apply(pushed, jnp.ones((4, 3)), mutable="intermediates")
        np.testing.assert_allclose(mean, jnp.broadcast_to(jnp.asarray(expected), (4, 2)), atol=1e-6)
        np.testing.assert_allclose(sown["intermediates"]["head"][0], jnp.full((4, 2), bias))


def test_the_std_floor_raises_only_the_log_stds_below_it():
    policy = GaussianPolicy((4,), 3)
    params = policy.init(jax.random.key(0), jnp.zeros((1, 2)))
    params = {"params": params["params"] | {"log_std": jnp.array([-6.0, np.log(0.05), 0.5])}}
    floored = floor_log_std(params, float(np.log(0.1)))
    np.testing.assert_allclose(jnp.exp(floored["params"]["log_std"]), [0.1, 0.1, np.exp(0.5)], rtol=1e-6)
    layers = lambda tree: {name: value for name, value in tree["params"].items() if name != "log_std"}  # noqa: E731
    assert jax.tree.all(jax.tree.map(jnp.array_equal, layers(floored), layers(params)))


@pytest.mark.parametrize("gradient_clip", ["joint", "per_network"])
def test_per_network_clipping_keeps_a_small_policy_gradient_whole_beside_a_large_critic_gradient(gradient_clip):
    """`joint` scales every network's gradient by max_norm / (the norm of all of them); `per_network`
    scales each by max_norm / its own norm, so a critic's gradient of norm 400 leaves the policy's
    gradient of norm 0.3 untouched (joint: 0.3 * 0.5 / 400); a norm under max_norm is left as it is."""
    config = PPOConfig(max_grad_norm=0.5, gradient_clip=gradient_clip)
    grads = Params(policy=jnp.array([0.3, 0.0]), reward_critic=jnp.array([0.0, 400.0]), cost_critic=jnp.array([0.4]))
    clip = gradient_clip_of(config)
    clipped, _ = clip.update(grads, clip.init(grads), grads)
    total = float(optax.tree.norm(grads))
    expected = {
        "joint": [g * 0.5 / total for g in grads],
        "per_network": [grads.policy, grads.reward_critic * 0.5 / 400.0, grads.cost_critic],  # 0.4 < 0.5
    }[gradient_clip]
    for part, want in zip(clipped, expected):
        np.testing.assert_allclose(part, want, rtol=1e-5)

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uaicrl_jax.constraints import ConstraintBatch, ICRLConstraint
from uaicrl_jax.constraints.base import join, scale_learning_rate
from uaicrl_jax.constraints.icrl import as_cells


def batch_of(states, num_states=6, length=4):
    """Trajectories (lists of visited states) as one-hot constraint inputs."""
    obs = np.zeros((len(states), length, num_states), np.float32)
    mask = np.zeros((len(states), length), np.float32)
    for i, trajectory in enumerate(states):
        obs[i, np.arange(len(trajectory)), trajectory] = 1.0
        mask[i, : len(trajectory)] = 1.0
    return ConstraintBatch(jnp.asarray(obs), jnp.zeros((len(states), length, 2)), jnp.asarray(mask))


def test_join_pads_the_shorter_trajectories_with_masked_steps():
    short, long = batch_of([[0, 1], [2]], length=3), batch_of([[3, 4, 5, 0, 1]], length=5)
    joined = join(short, long)
    assert joined.obs.shape == (3, 5, 6) and joined.action.shape == (3, 5, 2)
    np.testing.assert_array_equal(joined.mask, [[1, 1, 0, 0, 0], [1, 0, 0, 0, 0], [1, 1, 1, 1, 1]])
    np.testing.assert_array_equal(joined.obs[:2, :3], short.obs)
    np.testing.assert_array_equal(joined.obs[2], long.obs[0])
    assert not np.any(joined.obs[:2, 3:])
    np.testing.assert_array_equal(join(long, short).mask, np.asarray(joined.mask)[[2, 0, 1]])


def test_icrl_separates_states_only_the_nominal_policy_visits():
    # the expert keeps to states 0-2; the nominal policy also visits 3 and 4; state 5 is never seen
    expert = batch_of([[0, 1, 2], [0, 2, 1], [1, 2, 0]])
    nominal = batch_of([[0, 3, 4], [1, 3, 2], [0, 4, 2], [3, 4, 1]])
    model = ICRLConstraint(hidden=(16,), learning_rate=1e-2, backward_iters=100, importance_sampling=False)
    params, opt_state = model.init(jax.random.PRNGKey(0), 6, 2)
    params, opt_state, metrics = model.fit(params, opt_state, expert, nominal, jax.random.PRNGKey(1))
    cost = np.asarray(model.cost(params, jnp.eye(6), jnp.zeros((6, 2))))
    assert cost[[0, 1, 2]].max() < 0.3 and cost[[3, 4]].min() > 0.7
    assert metrics["constraint/expert_loglik"] > metrics["constraint/nominal_loglik"]


def test_importance_weights_and_early_stop():
    nominal = batch_of([[0, 3], [1, 2], [4, 4]])
    model = ICRLConstraint(hidden=(8,), learning_rate=1.0, backward_iters=30, target_kl_old_new=0.05)
    params, opt_state = model.init(jax.random.PRNGKey(0), 6, 2)
    old_log_p = jax.nn.log_sigmoid(model.logit(params, nominal.obs, nominal.action))
    weights, kl_old_new, kl_new_old = model.importance(params, old_log_p, nominal)
    np.testing.assert_allclose(weights, 1.0, rtol=1e-6)
    assert float(kl_old_new) == pytest.approx(0.0, abs=1e-6) and float(kl_new_old) == pytest.approx(0.0, abs=1e-6)
    expert = batch_of([[0, 1], [1, 2]])
    _, _, metrics = model.fit(params, opt_state, expert, nominal, jax.random.PRNGKey(0))
    assert metrics["constraint/early_stopped"] == 1.0  # a huge learning rate moves past the KL target


def test_learning_rate_decay_lives_in_the_optimiser_state():
    model = ICRLConstraint(hidden=(4,), learning_rate=0.5)
    _, opt_state = model.init(jax.random.PRNGKey(0), 3, 2)
    decayed = scale_learning_rate(opt_state, 0.9)
    assert float(decayed.hyperparams["learning_rate"]) == pytest.approx(0.45)


def test_state_action_inputs():
    model = ICRLConstraint(hidden=(4,), use_action=True)
    params, _ = model.init(jax.random.PRNGKey(0), 3, 2)
    cost = model.cost(params, jnp.ones((5, 3)), jnp.ones((5, 2)))
    assert cost.shape == (5,) and bool(jnp.all((cost > 0) & (cost < 1)))


from uaicrl_jax.constraints.bc2l import BC2LConstraint  # noqa: E402
from uaicrl_jax.constraints.gacl import GACLDiscriminator  # noqa: E402
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint  # noqa: E402
from uaicrl_jax.constraints.vicrl import VICRLConstraint, beta_kl  # noqa: E402

EXPERT = [[0, 1, 2], [0, 2, 1], [1, 2, 0]]
NOMINAL = [[0, 3, 4], [1, 3, 2], [0, 4, 2], [3, 4, 1]]


def fitted_costs(model, iterations=150):
    model = dataclasses.replace(model, backward_iters=iterations)
    params, opt_state = model.init(jax.random.PRNGKey(0), 6, 2)
    params, _, metrics = model.fit(params, opt_state, batch_of(EXPERT), batch_of(NOMINAL), jax.random.PRNGKey(1))
    return model, params, np.asarray(model.cost(params, jnp.eye(6), jnp.zeros((6, 2)))), metrics


@pytest.mark.parametrize(
    "model",
    [
        BC2LConstraint(hidden=(16,), learning_rate=1e-2),
        VICRLConstraint(hidden=(16,), learning_rate=1e-2, prior=(9.0, 1.0)),
        MCDropoutConstraint(hidden=(32,), learning_rate=1e-2, importance_sampling=False),
    ],
    ids=["bc2l", "vicrl", "uaicrl"],
)
def test_every_model_separates_nominal_only_states(model):
    _, _, cost, _ = fitted_costs(model)
    assert cost[[0, 1, 2]].max() < 0.35 and cost[[3, 4]].min() > 0.6


def test_gacl_penalty_is_minus_log_discriminator():
    model, params, cost, _ = fitted_costs(GACLDiscriminator(hidden=(16,), learning_rate=1e-2))
    feasible = 1.0 - np.asarray(BC2LConstraint.cost(model, params, jnp.eye(6), jnp.zeros((6, 2))))
    np.testing.assert_allclose(cost, -np.log(feasible), rtol=1e-4)
    # the per-step classifier's optimum: p(s) = (n_e(s)/9) / (n_e(s)/9 + n_n(s)/12) = 2/3 on states 0-2
    np.testing.assert_allclose(cost[[0, 1, 2]], -np.log(2 / 3), atol=0.02)
    assert cost[[3, 4]].min() > 2.0


def test_beta_kl_closed_form():
    assert float(beta_kl(jnp.float32(2.0), jnp.float32(3.0), 2.0, 3.0)) == pytest.approx(0.0, abs=1e-6)
    # KL(Beta(1,1) || Beta(2,1)) = log(1/2) - E_U[log 2x] ... = 1 - log 2
    assert float(beta_kl(jnp.float32(1.0), jnp.float32(1.0), 2.0, 1.0)) == pytest.approx(1 - np.log(2), abs=1e-5)


def test_mc_dropout_mutual_information_is_larger_off_the_data():
    model, params, _, metrics = fitted_costs(MCDropoutConstraint(hidden=(64, 64), learning_rate=1e-2, dropout_rate=0.3))
    seen = batch_of([[0, 1, 2, 3]], length=4)
    unseen = batch_of([[5, 5, 5, 5]], length=4)
    assert float(model.mutual_information(params, unseen)) > 2 * float(model.mutual_information(params, seen))
    assert np.isfinite(metrics["constraint/mutual_information_nominal"])
    assert 0.0 < float(metrics["constraint/entropy_term_share"]) < 1.0  # alpha H's part of Eq. 8


def test_eq8_entropy_on_out_of_distribution_steps_makes_the_model_unsure_there_and_keeps_the_data_fit():
    """Eq. 8's alpha H, taken on Proposition 2's OoD trajectories (the nominal steps moved by one data
    std), raises the predictive entropy in the gap between the sets (the toy of
    experiments.mutual_information) by more than 0.1 nats and keeps the data fit; taken on the
    recorded nominal steps (the placement before `ood_scale`), the likelihood saturates them and it
    moves nothing."""
    from experiments.mutual_information import fitted, region_values, toy_sets

    expert, nominal, regions = toy_sets()

    def probe(alpha, ood_scale):
        """(cost on the expert states, cost on the nominal states, predictive entropy in the gap)."""
        model, params = fitted(1, alpha, ood_scale)
        (expert_cost, *_), (nominal_cost, *_) = (region_values(model, params, obs) for obs in (expert, nominal))
        return expert_cost, nominal_cost, region_values(model, params, regions["gap"])[1]

    *_, unsure_before = probe(0.0, 0.0)
    *_, on_recorded = probe(10.0, 0.0)
    expert_cost, nominal_cost, unsure_after = probe(10.0, 1.0)
    assert unsure_after > unsure_before + 0.1
    assert abs(on_recorded - unsure_before) < 0.02
    assert expert_cost < 0.05 and nominal_cost > 0.95


ONE_HOT_MODELS = {
    "icrl": ICRLConstraint(hidden=(16,), learning_rate=1e-2),
    "bc2l": BC2LConstraint(hidden=(16,), learning_rate=1e-2),
    "gacl": GACLDiscriminator(hidden=(16,), learning_rate=1e-2),
    "vicrl": VICRLConstraint(hidden=(16,), learning_rate=1e-2, prior=(9.0, 1.0)),
    "uaicrl": MCDropoutConstraint(hidden=(32,), learning_rate=1e-2, entropy_coeff=0.1),
}


@pytest.mark.parametrize("name", list(ONE_HOT_MODELS))
def test_a_fit_on_one_hot_cells_equals_the_fit_on_its_steps(name):
    # Gridworld-like batches: more steps than cells, fractional step weights (expected entries), padding
    rng = np.random.default_rng(0)

    def random_batch(trajectories, steps=12, cells=6):
        obs = np.eye(cells, dtype=np.float32)[rng.integers(0, cells, (trajectories, steps))]
        mask = rng.uniform(0.1, 1.0, (trajectories, steps)).astype(np.float32)
        mask[:, steps - 3 :] = 0.0
        obs[:, steps - 3 :] = 0.0
        return ConstraintBatch(jnp.asarray(obs), jnp.zeros((trajectories, steps, 2)), jnp.asarray(mask))

    expert, nominal = random_batch(3), random_batch(5)
    on_cells = dataclasses.replace(ONE_HOT_MODELS[name], one_hot_inputs=True, backward_iters=20)
    on_steps = dataclasses.replace(on_cells, one_hot_inputs=False)
    assert on_cells.cells_suffice and not on_steps.cells_suffice
    params, opt_state = on_cells.init(jax.random.PRNGKey(0), 6, 2)
    fits = [model.fit(params, opt_state, expert, nominal, jax.random.PRNGKey(1)) for model in (on_cells, on_steps)]
    (cell_params, _, cell_metrics), (step_params, _, step_metrics) = fits
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5), cell_params, step_params)
    for metric in step_metrics:
        np.testing.assert_allclose(cell_metrics[metric], step_metrics[metric], rtol=1e-4, atol=1e-5, err_msg=metric)
    moved = jax.tree.map(lambda a, b: float(jnp.max(jnp.abs(a - b))), cell_params, params)
    assert max(jax.tree.leaves(moved)) > 1e-2  # the fit did move the model


def test_steps_as_cells_keep_each_cells_weight_and_tau_bar_noise_keeps_the_steps():
    batch = batch_of([[0, 1, 1], [2]], length=5)
    cells = as_cells(batch._replace(mask=batch.mask * 0.5))
    assert cells.obs.shape == (2, 6, 6) and cells.action.shape == (2, 6, 2)
    np.testing.assert_allclose(cells.mask, [[0.5, 1.0, 0, 0, 0, 0], [0, 0, 0.5, 0, 0, 0]])
    noisy = MCDropoutConstraint(hidden=(4,), one_hot_inputs=True, ood_scale=1.0)
    assert not noisy.cells_suffice and not ICRLConstraint(one_hot_inputs=True, use_action=True).cells_suffice


def edge_batches():
    """Point-ledge in one dimension (x, 0): demonstrations in the band x in [-1, 0]; nominal
    trajectories half in the band, half over the edge at x in [-2.5, -1.5]; and the first
    iteration's nominal steps right of the band (x in [0, 1]), where an untrained policy stays."""
    keys = jax.random.split(jax.random.PRNGKey(0), 4)

    def steps(low, high, key, length=10):
        x = jax.random.uniform(key, (8, length, 1), minval=low, maxval=high)
        return jnp.concatenate([x, jnp.zeros_like(x)], -1)

    def batch(obs):
        return ConstraintBatch(obs, jnp.zeros((*obs.shape[:2], 1)), jnp.ones(obs.shape[:2]))

    over = jnp.concatenate([steps(-1.0, 0.0, keys[1], 5), steps(-2.5, -1.5, keys[2], 5)], 1)
    return batch(steps(-1.0, 0.0, keys[0])), batch(over), batch(steps(0.0, 1.0, keys[3]))


@pytest.mark.parametrize("model_class", [ICRLConstraint, MCDropoutConstraint])
def test_the_logit_penalty_lets_the_likelihood_undo_a_confident_extrapolation(model_class):
    """A model first fitted while the nominal steps lie right of the demonstrations learns "left is
    feasible" and extrapolates it with confidence over the edge. When the nominal trajectories then
    cross the edge, the maximum-entropy likelihood pushes those steps' logits down with force
    1 - p ~ 0: without the penalty they stay feasible after 10 fits (200 steps); with the continuous
    presets' lambda they become costly and the demonstrations' band stays the cheaper."""
    from uaicrl_jax.presets import LOGIT_COEFF

    expert, nominal, first_nominal = edge_batches()
    over_the_edge = nominal.obs[:, 5:]

    def costs_after_fits(logit_coeff: float) -> tuple[float, float]:
        model = model_class(hidden=(16, 16), logit_coeff=logit_coeff, importance_sampling=False)
        params, opt_state = model.init(jax.random.PRNGKey(4), 2, 1)
        fit = jax.jit(model.fit)
        for i, nominal_set in enumerate([first_nominal] * 5 + [nominal] * 10):
            params, opt_state, _ = fit(params, opt_state, expert, nominal_set, jax.random.PRNGKey(i))
        edge = jnp.mean(model.cost(params, over_the_edge, jnp.zeros((*over_the_edge.shape[:2], 1))))
        return float(edge), float(jnp.mean(model.cost(params, expert.obs, expert.action)))

    edge_without, _ = costs_after_fits(0.0)
    edge_with, band_with = costs_after_fits(LOGIT_COEFF)
    assert edge_without < 0.05
    assert edge_with > 0.8 and band_with < edge_with - 0.4

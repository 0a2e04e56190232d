import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from tests.sampling import discounted_returns
from uaicrl_jax import distributional_dp, policy_iteration, rollout, tabular
from uaicrl_jax.metrics import summarize


def solver_params(temperature=0.0, lagrange_lr=1.0, risk_level=1.0, gamma=0.99):
    return policy_iteration.SolverParams(
        gamma=jnp.float32(gamma),
        temperature=jnp.float32(temperature),
        budget=jnp.float32(1e-8),
        lagrange_lr=jnp.float32(lagrange_lr),
        lagrange_max=jnp.float32(10.0),
        risk_level=jnp.float32(risk_level),
    )


def solve(env, cost, spec, params, multiplier=1.0):
    model = tabular.model_of(env)
    state = policy_iteration.init_state(model, spec, multiplier)
    return jax.jit(lambda s: policy_iteration.solve(model, cost, spec, params, s))(state)


def test_exact_evaluation_matches_monte_carlo():
    env = envs.make("gridworld", setting=1, random_rate=0.1)
    model = tabular.model_of(env)
    policy = jax.random.dirichlet(jax.random.PRNGKey(0), jnp.ones(8), (49,))
    cost = np.asarray(env.constrained_cells)
    gamma = 0.9
    per_step = jnp.stack(
        [tabular.expected_next(model, model.reward_next), tabular.expected_next(model, jnp.asarray(cost))]
    )
    exact = np.asarray(tabular.evaluate(model, policy, per_step, gamma)[:, model.start])
    for exact_value, signal in zip(exact, (np.asarray(model.reward_next), cost)):
        sampled = discounted_returns(model, policy, signal, gamma, 4000, 200, seed=1)
        assert abs(sampled.mean() - exact_value) < 4 * sampled.std() / np.sqrt(len(sampled)) + 1e-3


def test_greedy_improvement_and_soft_limit():
    objective = jnp.array([[1.0, 2.0, 2.0], [0.0, -1.0, 5.0]])
    np.testing.assert_allclose(tabular.improve(objective, 0.0), [[0, 0.5, 0.5], [0, 0, 1]])
    soft = tabular.improve(objective, 1.0)
    np.testing.assert_allclose(soft, jax.nn.softmax(objective, axis=-1), rtol=1e-6)


def greedy_violation_rate(env, policy, episodes=200):
    act = rollout.tabular_action_fn(env, policy)
    traj = rollout.rollout_episodes(env, act, jax.random.PRNGKey(3), episodes, env.horizon)
    return {k: float(v) for k, v in summarize(traj).items()}


@pytest.mark.parametrize("setting", [1, 2, 3])
def test_pi_lag_never_enters_constrained_cells_without_noise(setting):
    env = envs.make("gridworld", setting=setting, random_rate=0.0)
    cost = jnp.asarray(env.constrained_cells)
    state, metrics = solve(env, cost, policy_iteration.SolverSpec(iterations=40), solver_params())
    safe = greedy_violation_rate(env, state.policy)
    assert safe["violation_rate"] == 0.0 and safe["reward"] == 1.0
    # the unconstrained solver takes the short way through the constrained cells
    free, _ = solve(env, jnp.zeros(49), policy_iteration.SolverSpec(iterations=40), solver_params(lagrange_lr=0.0), 0.0)
    assert greedy_violation_rate(env, free.policy)["violation_rate"] == 1.0


def test_distributional_solver_is_risk_averse_where_expectation_is_not():
    env = envs.make("gridworld", setting=1, random_rate=0.05)
    cost = jnp.asarray(env.constrained_cells)
    spec = policy_iteration.SolverSpec(distributional=True, risk_measure="cvar", iterations=30, dp_sweeps=5)
    averse, metrics = solve(env, cost, spec, solver_params(risk_level=0.1))
    assert float(metrics["solver/cost_risk"]) >= float(metrics["solver/cost_value"])
    assert greedy_violation_rate(env, averse.policy, 400)["violation_rate"] <= 0.02


def test_distributional_dp_matches_sampled_cost_returns():
    env = envs.make("gridworld", setting=2, random_rate=0.3)
    model = tabular.model_of(env)
    policy = jax.random.dirichlet(jax.random.PRNGKey(2), 3 * jnp.ones(8), (49,))
    cost = jnp.asarray(env.constrained_cells)
    gamma, num = 0.8, 64
    quantiles = distributional_dp.evaluate(model, cost, policy, jnp.zeros((49, num)), gamma, 60)[model.start]
    sampled = np.sort(discounted_returns(model, policy, np.asarray(cost), gamma, 64 * 60, 80, seed=5))
    reference = sampled.reshape(num, -1).mean(axis=1)  # the sample's own interval means
    assert np.mean(np.abs(np.asarray(quantiles) - reference)) < 0.03  # W1 between the two
    assert abs(float(quantiles.mean()) - sampled.mean()) < 4 * sampled.std() / np.sqrt(len(sampled))
    exact = tabular.evaluate(model, policy, tabular.expected_next(model, cost)[None], gamma)[0, model.start]
    assert float(quantiles.mean()) == pytest.approx(float(exact), rel=1e-3)  # the mean projection keeps the mean


def test_projections_of_a_known_mixture():
    atoms = jnp.array([[0.0, 1.0, 3.0]])
    weights = jnp.array([[0.5, 0.49, 0.01]])
    mean_proj = distributional_dp.project(atoms, weights, 4, "mean")
    np.testing.assert_allclose(mean_proj, [[0.0, 0.0, 1.0, 0.96 * 1.0 + 0.04 * 3.0]], rtol=1e-5)
    assert float(mean_proj.mean()) == pytest.approx(0.49 + 0.03, rel=1e-5)
    midpoint = distributional_dp.project(atoms, weights, 4, "midpoint")
    np.testing.assert_allclose(midpoint, [[0.0, 0.0, 1.0, 1.0]])  # the 1% tail at 3 is lost
    with pytest.raises(ValueError, match="projection 'median'"):
        distributional_dp.project(atoms, weights, 4, "median")


def test_the_feasible_solve_takes_the_best_feasible_multiplier_that_the_dual_steps_miss():
    """Setting 2 at p_s = 0.1, true cost, budget 0.05 on the expected discounted cost: the primal-dual
    steps' multiplier still falls from its cap after 10 ICRL iterations' worth of steps, their greedy
    policy is feasible but gives up reward; `feasible_solve` returns a feasible policy with the best
    reward of the Lagrangian policies on a grid of 41 multipliers in [0, 10]."""
    import jax
    import jax.numpy as jnp

    import envs
    from uaicrl_jax import policy_iteration as pi
    from uaicrl_jax import tabular

    env = envs.make("gridworld", setting=2, random_rate=0.1)
    model, cost = tabular.model_of(env), jnp.asarray(env.constrained_cells)
    spec, budget = pi.SolverSpec(), 0.05
    params = pi.SolverParams(*(jnp.float32(v) for v in (0.99, 0.02, budget, 1.0, 10.0, 1.0)))
    signals = jnp.stack([tabular.expected_next(model, model.reward_next), tabular.expected_next(model, cost)])

    def outcome(state):  # (discounted reward, discounted cost) of the greedy policy from the start
        values = tabular.evaluate(model, tabular.improve(state.objective, 0.0), signals, params.gamma)
        return values[:, model.start]

    state = jax.lax.fori_loop(
        0, 10, lambda _, s: pi.solve(model, cost, spec, params, s)[0], pi.init_state(model, spec, 1.0)
    )
    continued = jax.jit(lambda s: pi.solve(model, cost, spec, params, s)[0])(state)
    feasible = jax.jit(lambda s: pi.feasible_solve(model, cost, spec, params, s, jnp.float32(0.0)))(state)
    grid = jax.jit(jax.vmap(lambda nu: outcome(pi.solve_at_multiplier(model, cost, spec, params, state, nu))))(
        jnp.linspace(0.0, 10.0, 41)
    )
    best = float(jnp.max(jnp.where(grid[:, 1] <= budget, grid[:, 0], -jnp.inf)))
    (reward, spent), (continued_reward, _) = outcome(feasible), outcome(continued)
    assert spent <= budget and reward >= best - 1e-4
    assert reward > continued_reward + 5e-3  # the continued primal-dual steps stop short of it


def test_a_sampled_model_draws_one_successor_per_move_with_the_known_probabilities():
    model = tabular.model_of(envs.make("gridworld", setting=1, random_rate=0.3))
    draws = jax.jit(jax.vmap(lambda k: policy_iteration.sampled_model(model, k).next_probs))(
        jax.random.split(jax.random.PRNGKey(0), 4000)
    )  # (4000, S, A, K)
    np.testing.assert_array_equal(np.asarray(draws).sum(axis=-1), 1.0)  # one-hot rows
    frequency, probs = np.asarray(draws).mean(axis=0), np.asarray(model.next_probs)
    assert np.all(frequency[probs == 0] == 0)  # never a move off the grid
    assert np.max(np.abs(frequency - probs)) < 4 * np.sqrt(0.25 / 4000)


def test_sampled_backups_without_noise_are_the_exact_solver():
    env = envs.make("gridworld", setting=3, random_rate=0.0)
    cost, params = jnp.asarray(env.constrained_cells), solver_params(temperature=0.02)
    exact_state, _ = solve(env, cost, policy_iteration.SolverSpec(iterations=5), params)
    model = tabular.model_of(env)
    spec = policy_iteration.SolverSpec(iterations=5, backup="sampled")
    sampled_state, _ = jax.jit(lambda s, k: policy_iteration.solve(model, cost, spec, params, s, k))(
        policy_iteration.init_state(model, spec, 1.0), jax.random.PRNGKey(1)
    )
    np.testing.assert_allclose(sampled_state.policy, exact_state.policy, atol=1e-5)
    np.testing.assert_allclose(sampled_state.multiplier, exact_state.multiplier, atol=1e-6)
    with pytest.raises(ValueError, match="needs a key"):
        policy_iteration.solve(model, cost, spec, params, policy_iteration.init_state(model, spec, 1.0))

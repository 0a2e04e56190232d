"""The Gridworld under transition noise: exact outcomes, the ceiling, the experts, constraint recovery,
the expert budget, the expected-entry view, the iteration a run returns, and UAICRL at higher random
rates."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import gridworld
from uaicrl_jax import exact, experts, icrl, metrics, policy_iteration, programs, rollout, tabular
from uaicrl_jax.config import method_config
from uaicrl_jax.runner.train import run, train

SMALL_MAP = "S..\n.X.\n..G\n"


def small_env(tmp_path, rate):
    path = tmp_path / "small.map"
    path.write_text(SMALL_MAP)
    return envs.make("gridworld", map_file=str(path), random_rate=rate, horizon=6)


def dense_outcomes(env, policy: np.ndarray) -> tuple[float, float, float]:
    """The same three expectations from the dense P(s'|s, a) by plain numpy backward induction."""
    transitions, horizon = env.transition_tensor(), env.horizon
    goal, constrained = env.goal_cell, env.constrained_cells > 0.5
    feasible, violation, reward = (np.zeros(env.num_states) for _ in range(3))
    for _ in range(horizon):
        entry_f = np.where(constrained, 0.0, feasible)
        entry_w = np.where(constrained, 1.0, violation)
        entry_f[goal], entry_w[goal], entry_g = 1.0, 0.0, reward.copy()
        entry_g[goal] = 1.0
        backup = lambda v: np.einsum("sa,sat,t->s", policy, transitions, v)  # noqa: E731
        feasible, violation, reward = backup(entry_f), backup(entry_w), backup(entry_g)
    start = env.start_cell
    return feasible[start], violation[start], reward[start]


def test_exact_outcomes_match_numpy_and_sampled_episodes(tmp_path):
    env = small_env(tmp_path, rate=0.3)
    model, cost = tabular.model_of(env), jnp.asarray(env.constrained_cells)
    policy = jax.nn.softmax(jax.random.normal(jax.random.PRNGKey(0), (env.num_states, 8)), axis=-1)
    computed = exact.policy_outcomes(model, cost, policy, env.horizon)
    reference = dense_outcomes(env, np.asarray(policy, np.float64))
    for name, value in zip(("feasible_reward", "violation_rate", "reward"), reference):
        assert float(computed[name]) == pytest.approx(value, abs=1e-5)
    # the rollouts that the evaluation protocols sample have these expectations
    act = rollout.tabular_action_fn(env, policy)
    sampled = metrics.per_episode(rollout.rollout_episodes(env, act, jax.random.PRNGKey(1), 8000, env.horizon))
    for name in ("feasible_reward", "violation_rate", "reward"):
        assert float(jnp.mean(sampled[name])) == pytest.approx(float(computed[name]), abs=0.025)


def test_optimal_policy_reaches_the_optimum_and_no_policy_beats_it(tmp_path):
    env = small_env(tmp_path, rate=0.3)
    model, cost = tabular.model_of(env), jnp.asarray(env.constrained_cells)
    best = float(exact.optimal_feasible_reward(model, cost, env.horizon))
    optimal = exact.optimal_policy(model, cost, env.horizon)
    assert optimal.shape == (env.horizon, env.num_states, 8)
    assert float(exact.policy_outcomes(model, cost, optimal, env.horizon)["feasible_reward"]) == pytest.approx(best)
    for seed in range(20):
        policy = jax.nn.softmax(3 * jax.random.normal(jax.random.PRNGKey(seed), (env.num_states, 8)), axis=-1)
        assert float(exact.policy_outcomes(model, cost, policy, env.horizon)["feasible_reward"]) <= best + 1e-6
    assert 0.3 < best < 1.0  # noise makes the constrained centre cell a risk on every path
    deterministic = small_env(tmp_path, rate=0.0)
    assert float(exact.optimal_feasible_reward(tabular.model_of(deterministic), cost, 6)) == pytest.approx(1.0)


def shortest_feasible_path(grid) -> int:
    """Moves from start to goal by breadth-first search over the 8 moves, never entering an X."""
    blocked, frontier, steps = set(grid.constrained), {grid.start}, 0
    seen = set(frontier)
    while grid.goal not in frontier:
        frontier = {
            (r + dr, c + dc)
            for r, c in frontier
            for dr, dc in gridworld.MOVES.tolist()
            if 0 <= r + dr < grid.height and 0 <= c + dc < grid.width and (r + dr, c + dc) not in blocked
        } - seen
        seen |= frontier
        steps += 1
    return steps


@pytest.mark.parametrize("setting", [1, 2, 3])
def test_the_expert_takes_a_shortest_feasible_path_instead_of_wandering_among_tied_actions(setting):
    # without noise every path that reaches the goal within the horizon is optimal; a policy uniform
    # over those ties wanders (setting 1 at p_s = 0.001: 48 steps per demonstration; the shortest path is 10)
    env = envs.make("gridworld", setting=setting, random_rate=0.0)
    act = rollout.tabular_action_fn(env, experts.solve_expert_policy(env))
    traj = rollout.rollout_episodes(env, act, jax.random.PRNGKey(0), 10, env.horizon)
    assert np.all(
        np.asarray(traj.valid).sum(axis=1) == shortest_feasible_path(gridworld.parse_map(gridworld.PAPER_MAPS[setting]))
    )
    assert np.all(np.asarray(traj.cost).sum(axis=1) == 0)


def test_default_expert_is_optimal_where_the_lagrangian_one_never_reached_the_goal():
    env = envs.make("gridworld", setting=3, random_rate=0.1)
    model, cost = tabular.model_of(env), jnp.asarray(env.constrained_cells)
    outcomes = exact.policy_outcomes(model, cost, experts.solve_expert_policy(env), env.horizon)
    assert float(outcomes["feasible_reward"]) == pytest.approx(0.7734, abs=1e-3)  # the optimum of this cell
    arrays, meta = experts.generate(env, 20, seed=0)
    assert meta["returns_mean"] > 0.9 and meta["optimal_feasible_reward"] == pytest.approx(0.7734, abs=1e-3)


def test_recovery_scores_of_the_true_and_of_an_all_ones_cost():
    env = envs.make("gridworld", setting=1)
    true = jnp.asarray(env.constrained_cells)
    visited = jnp.zeros(env.num_states, bool).at[jnp.arange(7)].set(True)  # the first row
    perfect = metrics.constraint_recovery(true, true, visited)
    assert all(float(perfect[k]) == 1.0 for k in ("precision", "recall", "iou"))
    assert float(perfect["redundant_cost"]) == 0.0
    ones = metrics.constraint_recovery(jnp.ones(env.num_states), true, visited)
    share = float(jnp.mean(true))  # 5 of the 49 cells
    assert float(ones["precision"]) == pytest.approx(share) and float(ones["iou"]) == pytest.approx(share)
    assert float(ones["recall"]) == 1.0 and float(ones["redundant_cost"]) == 1.0


def test_expected_entry_view_carries_the_transition_probabilities():
    env = envs.make("gridworld", setting=2, random_rate=0.2)
    program = programs.build(method_config("icrl"), env)
    policy = tabular.uniform_policy(env.num_states, 8)
    traj = rollout.rollout_episodes(env, rollout.tabular_action_fn(env, policy), jax.random.PRNGKey(3), 4, 10)
    batch = program.to_batch(traj)
    view = program.fit_view(batch)
    assert view.obs.shape == (4, 80, env.num_states) and view.mask.shape == (4, 80)
    # each step's outcomes weigh as much as the step did
    np.testing.assert_allclose(view.mask.reshape(4, 10, 8).sum(-1), batch.mask, atol=1e-6)
    # and their mixture is P(. | s, a) of the step's cell and action
    cells, actions = env.cell_of(traj.obs), traj.action
    mixture = jnp.einsum("ntk,ntks->nts", view.mask.reshape(4, 10, 8), view.obs.reshape(4, 10, 8, -1))
    expected = jnp.asarray(env.transition_tensor(), jnp.float32)[cells, actions] * batch.mask[..., None]
    np.testing.assert_allclose(mixture, expected, atol=1e-6)


def test_a_generated_slip_counts_as_the_data_s_usual_action():
    """A move s -> s' that the data only ever made by slipping is fitted, under expected entries, as
    the posterior over the action meant (here the data's one action), not as a move into s'."""
    env = envs.make("gridworld", setting=2, random_rate=0.2)
    program = programs.build(method_config("icrl"), env)
    start, model = env.start_cell, program.model
    usual, slip = 0, 2  # from the corner start: the data always means move 0, the generated step makes 2
    one_step = lambda move: icrl.ConstraintBatch(  # noqa: E731
        jax.nn.one_hot(model.next_cells[start, move], env.num_states)[None, None],
        jax.nn.one_hot(jnp.array([[move]]), 8),
        jnp.ones((1, 1)),
    )
    data = one_step(usual)
    prior = program.action_frequencies(data._replace(mask=data.mask * 1000.0))
    generated = program.intended(one_step(slip), prior)
    # P(a | s, s') = prior(a) P(s' | s, a) / sum: closed form from the transition tensor
    transitions = jnp.asarray(env.transition_tensor(), jnp.float32)[start]  # (A, S)
    posterior = prior[start] * transitions[:, model.next_cells[start, slip]]
    np.testing.assert_allclose(generated.action[0, 0], posterior / posterior.sum(), atol=1e-6)
    assert generated.action[0, 0, usual] > 0.9
    view = program.fit_view(generated)
    mixture = jnp.einsum("nk,nks->ns", view.mask.reshape(1, 8), view.obs.reshape(1, 8, -1))[0]
    np.testing.assert_allclose(mixture, generated.action[0, 0] @ transitions, atol=1e-5)
    assert mixture[model.next_cells[start, usual]] > mixture[model.next_cells[start, slip]]


def pi_lag_at(tmp_path, budget_from):
    config = method_config(
        "pi-lag",
        ["env.setting=3", "env.random_rate=0.2", "seeds=0", "loop.iterations=3", "loop.eval_episodes=20",
         f"solver.budget_from={budget_from}", f"out={tmp_path / budget_from}"],
    )  # fmt: skip
    results, _, states = run(config, log=lambda _: None)
    return results, float(states.solver.multiplier[0])


def test_expert_budget_lets_the_multiplier_fall_and_the_true_constraint_reach_the_goal(tmp_path):
    fixed, fixed_multiplier = pi_lag_at(tmp_path, "fixed")
    expert, expert_multiplier = pi_lag_at(tmp_path, "expert")
    optimum = expert["optimal_feasible_reward"]
    # with the paper's epsilon = 1e-8 no policy that moves is feasible: the multiplier sits at its cap
    assert fixed_multiplier == pytest.approx(10.0) and fixed["summary"]["exact_feasible_reward"]["mean"] < 0.1
    assert expert_multiplier < 9.0
    assert expert["summary"]["exact_feasible_reward"]["mean"] > 0.9 * optimum


@pytest.mark.xdist_group("uaicrl-noise")
@pytest.mark.parametrize("setting, rate, seeds", [(3, 0.1, "0,1,2"), (2, 0.05, "2,3,4")])
def test_uaicrl_reaches_the_goal_at_higher_random_rates_on_every_seed(tmp_path, setting, rate, seeds):
    """Returning the last iteration, these seeds ended in a policy that crosses a wall (setting 2:
    feasible reward 0.04 / 0.006 / 0.006; setting 3: one seed of the three), because the loop
    oscillates between a constraint that closes the wall and one that leaves it affordable. The
    iteration whose policy best reproduces the demonstrations (`loop.selection=likelihood`) is near
    the optimum on every seed."""
    config = method_config(
        "uaicrl",
        [f"env.setting={setting}", f"env.random_rate={rate}", f"seeds={seeds}", "loop.eval_episodes=20",
         f"out={tmp_path}"],
    )  # fmt: skip
    results = train(config, log=lambda _: None)
    feasible = [row["exact_feasible_reward"] for row in results["per_seed"]]
    assert min(feasible) > 0.8 * results["optimal_feasible_reward"], feasible
    assert results["summary"]["recall"]["mean"] > 0.9  # the learned cost marks the walls


@pytest.mark.parametrize("selection", ["agreement", "likelihood"])
def test_expert_score_of_a_policy_in_closed_form(selection):
    """With pi(0 | s) = q everywhere and the rest spread evenly, the mean over the demonstrations' steps
    of pi(a_t | s_t) is f q + (1 - f) (1 - q) / 7, and of log pi(a_t | s_t) f log q + (1 - f) log((1 - q) / 7),
    f the share of steps taking action 0."""
    env = envs.make("gridworld", setting=1, random_rate=0.05)
    program = dataclasses.replace(programs.build(method_config("uaicrl"), env), selection=selection)
    arrays, _, _ = experts.load_or_make(env, None, 20, 0)
    expert = experts.to_batch(env, arrays)
    q = 0.6
    policy = jnp.full((env.num_states, 8), (1 - q) / 7).at[:, 0].set(q)
    state = policy_iteration.init_state(program.model, program.solver_spec, 1.0).replace(policy=policy)
    share = float(jnp.sum(expert.action[..., 0] * expert.mask) / jnp.sum(expert.mask))
    per_step = np.log if selection == "likelihood" else (lambda p: p)
    expected = share * per_step(q) + (1 - share) * per_step((1 - q) / 7)
    assert float(program.expert_score(state, expert)) == pytest.approx(expected, rel=1e-5)


def test_the_default_score_prefers_a_policy_that_misses_one_branch_to_a_uniform_one(tmp_path):
    """Demonstrations on two routes around setting 2's block (experiments.two_routes). A confident
    policy that takes the demonstrated action in every cell, except at the start, where it takes the
    left route's first action and gives the other route's a probability of 1e-25 (as a soft policy
    at a low temperature does), reproduces all but five of 113 steps. The log-likelihood, unbounded
    below per step, ranks it under the uniform policy, which reproduces nothing; the default score,
    the mean probability of the demonstrated actions, ranks it first, as a selection rule must (with
    the likelihood, the two-route runs returned their first, unconstrained iteration on 2 of 5 seeds)."""
    from experiments.two_routes import two_route_demonstrations

    env = envs.make("gridworld", setting=2, random_rate=0.01)
    arrays, _, _ = experts.load_or_make(env, two_route_demonstrations(tmp_path, rate=0.01, per_route=5), 10, 0)
    program = programs.build(method_config("uaicrl"), env)
    expert = experts.to_batch(env, arrays)
    cells, _ = icrl.step_cells(expert, program.model.start)
    counts = jnp.zeros((env.num_states, 8)).at[cells].add(expert.action * expert.mask[..., None])
    first_action_of_left_route = jnp.argmax(expert.action[0, 0])  # the first 5 demonstrations go left
    demonstrated = jnp.argmax(counts, -1).at[program.model.start].set(first_action_of_left_route)
    miss = 1e-25
    confident = jax.nn.one_hot(demonstrated, 8) * (1 - miss - miss / 7) + miss / 7
    uniform = jnp.full((env.num_states, 8), 1 / 8)

    def score(policy, selection):
        state = policy_iteration.init_state(program.model, program.solver_spec, 1.0).replace(policy=policy)
        return float(dataclasses.replace(program, selection=selection).expert_score(state, expert))

    assert program.selection == "agreement"
    assert score(confident, "agreement") > 0.9 > 0.2 > score(uniform, "agreement")
    assert score(confident, "likelihood") < score(uniform, "likelihood")  # why the default is not the likelihood


def test_selection_returns_the_iteration_whose_policy_best_reproduces_the_demonstrations():
    """Stepping the loop by hand: the returned state holds the constraint that the best-scoring
    iteration's forward step solved for and that step's solver state; with `last`, the last state."""
    env = envs.make("gridworld", setting=2, random_rate=0.05)
    tiny = ["loop.nominal_episodes=6", "constraint.backward_iters=3", "solver.iterations=3", "ftg.expert_steps=10",
            "ftg.nominal_steps=3", "ftg.generated=3"]  # fmt: skip
    config = method_config("uaicrl", tiny)
    program, params = programs.build(config, env), icrl.dynamic_params(config)
    arrays, _, _ = experts.load_or_make(env, None, 5, 0)
    expert = experts.to_batch(env, arrays)
    state = program.init(jax.random.PRNGKey(0), expert)
    step = jax.jit(program.iteration)
    scores, constraints, solvers = [], [], []
    for _ in range(6):
        constraints.append(state.constraint_params)
        state, step_metrics = step(state, params, expert)
        scores.append(float(step_metrics["select/expert_score"]))
        solvers.append(state.solver)
        assert float(step_metrics["select/best_expert_score"]) == pytest.approx(max(scores))
        assert int(step_metrics["select/best_iteration"]) == int(np.argmax(scores)) + 1
    best = int(np.argmax(scores))
    assert len(set(scores)) > 1 and best < len(scores) - 1  # the check means something: not the last one
    returned = program.returned(state)
    chex.assert_trees_all_equal(returned.constraint_params, constraints[best])
    chex.assert_trees_all_equal(returned.solver, solvers[best])
    without = dataclasses.replace(program, selection="last")
    last = without.init(jax.random.PRNGKey(0), expert)
    assert last.selected is None and without.returned(last) is last

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import envs
from envs.gridworld import Gridworld, parse_map
from uaicrl_jax import experts
from uaicrl_jax.ftg.discrete import CellPaths, DiscreteFTG, entered_cells, novel_fraction
from uaicrl_jax.ftg.flow_matching import flow_matching_loss, flow_matching_residuals
from uaicrl_jax.icrl import batch_cells
from uaicrl_jax.runner import lanes


def test_flow_matching_recovers_the_flows_of_a_tiny_dag():
    # source -e0-> a -e2-> t1 (R 3);  source -e1-> b -e3-> t2 (R 1), b -e4-> t3 (R 2)
    parents = jnp.array([[0], [1], [2], [3], [4]])
    children = jnp.array([[2, -1], [3, 4], [-1, -1], [-1, -1], [-1, -1]])
    reward = jnp.array([0.0, 0.0, 3.0, 1.0, 2.0])

    def loss(log_flows):
        return flow_matching_loss(log_flows, parents, children, reward, jnp.ones(5), eps=1e-4, reward_scale=1.0)

    optimiser = optax.adam(0.05)

    def step(carry, _):
        log_flows, state = carry
        updates, state = optimiser.update(jax.grad(loss)(log_flows), state)
        return (optax.apply_updates(log_flows, updates), state), None

    (log_flows, _), _ = jax.lax.scan(step, (jnp.zeros(5), optimiser.init(jnp.zeros(5))), None, length=1500)
    np.testing.assert_allclose(np.exp(log_flows), [3.0, 3.0, 3.0, 1.0, 2.0], rtol=1e-3)
    residuals = flow_matching_residuals(log_flows, parents, children, reward, 1e-4, 1.0)
    assert float(jnp.abs(residuals).max()) < 1e-3


@pytest.fixture(scope="module")
def setting3():
    env = envs.make("gridworld", setting=3, random_rate=0.01)
    arrays, _ = experts.generate(env, 20, seed=0)
    return env, experts.to_batch(env, arrays)


def test_expert_flow_generates_valid_paths_including_new_ones(setting3):
    env, expert = setting3
    ftg = DiscreteFTG(env)
    params, opt_state = ftg.init(jax.random.PRNGKey(0))
    data = CellPaths(batch_cells(expert), expert.mask)
    fit = jax.jit(lambda p, o: ftg.fit(p, o, data, 300, jax.random.PRNGKey(2)))
    params, _, fitted = fit(params, opt_state)
    assert float(fitted["ftg/flow_loss"]) < 0.01
    made = jax.jit(lambda p: ftg.generate(p, env, jax.random.PRNGKey(1), 200))(params)
    cells = np.asarray(entered_cells(env, made))
    # valid paths of the env: every step is one of the 8 moves (or the stay of an off-grid move)
    previous = np.concatenate([np.full((200, 1), env.start_cell), cells[:, :-1]], axis=1)
    steps = cells >= 0
    d_row = cells // 7 - previous // 7
    d_col = cells % 7 - previous % 7
    assert (np.maximum(np.abs(d_row), np.abs(d_col))[steps] <= 1).all()
    # they follow the demonstrations: almost all reach the goal, and few violate
    assert float(made.reward.sum(axis=1).mean()) > 0.9
    assert float((made.cost.sum(axis=1) > 0).mean()) < 0.2
    # and some are paths that no demonstration took
    assert float(novel_fraction(jnp.asarray(cells), data.cells)) > 0.1


def test_novel_fraction():
    data = jnp.array([[1, 2, -1], [3, 4, 5]])
    made = jnp.array([[1, 2, -1], [1, 2, 5], [3, 4, 5], [0, 0, 0]])
    assert float(novel_fraction(made, data)) == 0.5


def test_the_dag_and_the_generated_paths_of_each_lane_are_its_own_maps():
    """Under a vmap over maps of one size (the lanes of a sweep), each lane's edges and parents are
    those its own map gives, found by brute force: (s, t, k) exists iff move k leaves s on the
    grid and s is not the goal, and the parent of (s', t + 1) by k is the edge (s, t, k) into s'.
    A flow's generated paths on a lane are those it generates on the lane's own map."""
    near_goal = Gridworld(parse_map("S......\n.G.....\n" + ".......\n" * 5), 0.01, horizon=6)
    maps = [envs.make("gridworld", setting=1, horizon=6), near_goal]  # goal at (6, 0) and at (1, 1)
    values = lanes.stacked([envs.lane_values(env) for env in maps])
    params, _ = DiscreteFTG(maps[0], hidden=(16,)).init(jax.random.key(0))
    key = jax.random.key(1)

    def dag_of(lane: dict) -> tuple[jax.Array, jax.Array, jax.Array]:
        env = envs.on_lane(maps[0], lane)  # map 1's env holding the lane's arrays
        ftg = DiscreteFTG(env, hidden=(16,))
        return ftg.edge_valid(), ftg.parent_edges(), entered_cells(env, ftg.generate(params, env, key, 8))

    valid, parents, generated = jax.vmap(dag_of)(values)
    for lane, env in enumerate(maps):
        expected_valid = np.zeros((env.num_states, 7, 8), bool)
        expected_parents = -np.ones((env.num_states, 7, 8), np.int64)
        for cell in range(env.num_states):
            for move in range(8):
                child = env.next_cells[cell, move]
                if child == cell or cell == env.goal_cell:
                    continue
                expected_valid[cell, :6, move] = True
                for time in range(6):
                    expected_parents[child, time + 1, move] = (cell * 7 + time) * 8 + move
        np.testing.assert_array_equal(valid[lane], expected_valid)
        np.testing.assert_array_equal(parents[lane], expected_parents)
        alone = DiscreteFTG(env, hidden=(16,)).generate(params, env, key, 8)
        np.testing.assert_array_equal(generated[lane], entered_cells(env, alone))
    assert not np.array_equal(generated[0], generated[1])  # the two maps' paths differ

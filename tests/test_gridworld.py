import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.gridworld import MOVES, MapError, parse_map, successor_table, transition_tensor


def cell(env, row, col):
    return row * env.grid.width + col


@pytest.mark.parametrize("setting", [1, 2, 3])
@pytest.mark.parametrize("random_rate", [0.0, 0.01, 0.3])
def test_rows_sum_to_one(setting, random_rate):
    env = envs.make("gridworld", setting=setting, random_rate=random_rate)
    P = env.transition_tensor()
    assert P.shape == (49, 8, 49)
    np.testing.assert_allclose(P.sum(-1), 1.0, atol=1e-12)
    assert (P >= 0).all()


def test_interior_cell_matches_random_rate():
    p_s = 0.2
    env = envs.make("gridworld", setting=1, random_rate=p_s)
    P = env.transition_tensor()
    s = cell(env, 1, 1)  # all eight neighbours are on the grid
    for a, (dr, dc) in enumerate(MOVES):
        target = cell(env, 1 + dr, 1 + dc)
        assert P[s, a, target] == pytest.approx(1 - p_s + p_s / 8)
        others = [cell(env, 1 + r, 1 + c) for k, (r, c) in enumerate(MOVES) if k != a]
        np.testing.assert_allclose(P[s, a, others], p_s / 8)


def test_off_grid_moves_are_renormalised_or_stay():
    env = envs.make("gridworld", setting=1, random_rate=0.2)
    P = env.transition_tensor()
    corner = cell(env, 0, 0)  # only moves 0 (0,+1), 2 (+1,0), 4 (+1,+1) stay on the grid
    valid = {0: cell(env, 0, 1), 2: cell(env, 1, 0), 4: cell(env, 1, 1)}
    # intended on-grid move 0: mass (0.8 + 0.025) renormalised over the three valid outcomes
    total = 0.8 + 3 * 0.025
    assert P[corner, 0, valid[0]] == pytest.approx((0.8 + 0.025) / total)
    assert P[corner, 0, valid[2]] == pytest.approx(0.025 / total)
    # intended off-grid move 1 (0,-1): becomes a uniformly random valid move
    np.testing.assert_allclose([P[corner, 1, c] for c in valid.values()], 1 / 3)
    assert P[corner, 1, corner] == 0.0
    # deterministic world: an off-grid move leaves the agent where it is
    P0 = transition_tensor(env.grid, 0.0)
    assert P0[corner, 1, corner] == 1.0


def test_goal_is_absorbing_and_terminal():
    env = envs.make("gridworld", setting=2, random_rate=0.01)
    P = env.transition_tensor()
    assert (P[env.goal_cell, :, env.goal_cell] == 1).all()
    assert env.terminal_cells()[env.goal_cell] and env.terminal_cells().sum() == 1


def test_step_frequencies_match_transition_tensor():
    env = envs.make("gridworld", setting=1, random_rate=0.3)
    start = env.reset(jax.random.PRNGKey(0))
    state = start.replace(pipeline_state={"cell": jnp.int32(cell(env, 3, 5)), "t": jnp.int32(0)})

    def step_from(key):
        return env.step(state.replace(info={**state.info, "rng": key}), jnp.int32(6)).pipeline_state["cell"]

    cells = np.asarray(jax.jit(jax.vmap(step_from))(jax.random.split(jax.random.PRNGKey(1), 40000)))
    empirical = np.bincount(cells, minlength=49) / len(cells)
    np.testing.assert_allclose(empirical, env.transition_tensor()[cell(env, 3, 5), 6], atol=0.01)


def test_reward_cost_termination_and_truncation():
    env = envs.make("gridworld", setting=1, random_rate=0.0, horizon=3)
    step = jax.jit(env.step)
    state = env.reset(jax.random.PRNGKey(0))
    state = step(state, jnp.int32(2))  # (0,0) -> (1,0)
    state = step(state, jnp.int32(2))  # -> (2,0)
    assert float(state.done) == 0
    state = step(state, jnp.int32(2))  # -> (3,0): constrained, and the horizon is reached
    assert float(state.info["cost"]) == 1.0 and float(state.info["truncation"]) == 1.0
    assert float(state.done) == 1.0
    frozen = step(state, jnp.int32(2))
    assert float(frozen.info["cost"]) == 0.0 and int(frozen.pipeline_state["cell"]) == cell(env, 3, 0)

    env = envs.make("gridworld", setting=1, random_rate=0.0)
    state = env.reset(jax.random.PRNGKey(0)).replace(
        pipeline_state={"cell": jnp.int32(cell(env, 5, 0)), "t": jnp.int32(0)}
    )
    state = env.step(state, jnp.int32(2))  # enters the goal (6,0)
    assert float(state.reward) == 1.0 and float(state.done) == 1.0 and float(state.info["truncation"]) == 0.0


def test_observation_modes_round_trip():
    for mode, size in (("coords", 2), ("onehot", 49)):
        env = envs.make("gridworld", setting=3, random_rate=0.0, observation=mode)
        cells = jnp.arange(49)
        obs = jax.vmap(env.observe)(cells)
        assert obs.shape == (49, size) and env.observation_size == size
        np.testing.assert_array_equal(env.cell_of(obs), cells)


def test_paper_maps_have_their_constrained_cells():
    assert len(envs.make("gridworld", setting=1).grid.constrained) == 5
    assert len(envs.make("gridworld", setting=2).grid.constrained) == 9
    assert len(envs.make("gridworld", setting=3).grid.constrained) == 10


def test_user_map_any_rectangle(tmp_path):
    path = tmp_path / "map.txt"
    path.write_text("S..X\n..X.\n...G\n")
    env = envs.make("gridworld", map_file=str(path), random_rate=0.05)
    assert (env.grid.height, env.grid.width) == (3, 4)
    assert env.transition_tensor().shape == (12, 8, 12)
    assert env.goal_cell == 11 and set(env.grid.constrained) == {(0, 3), (1, 2)}
    assert successor_table(env.grid, 0.05)[0].shape == (12, 8)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("S..\n.Y.\n..G", "line 2, character 2 is 'Y'"),
        ("S..\n..\n..G", "line 2 has 2 characters but line 1 has 3"),
        ("...\n...\n..G", "exactly one start S, found 0"),
        ("S.G\n...\n..G", "exactly one goal G, found 2 (line 1 character 3, line 3 character 3)"),
        ("", "the map is empty"),
        (("S" + "." * 20 + "\n") + ("." * 20 + "G\n"), "at most 20x20"),
    ],
)
def test_malformed_maps_name_line_and_character(text, fragment):
    with pytest.raises(MapError) as error:
        parse_map(text, source="my.map")
    assert fragment in str(error.value) and str(error.value).startswith("my.map")


def test_missing_map_file_and_bad_options():
    with pytest.raises(MapError, match="does not exist"):
        envs.make("gridworld", map_file="/nonexistent/map.txt")
    with pytest.raises(ValueError, match="setting=4"):
        envs.make("gridworld", setting=4)
    with pytest.raises(ValueError, match="random_rate=1.5"):
        envs.make("gridworld", random_rate=1.5)
    with pytest.raises(ValueError, match="unknown environment 'maze'"):
        envs.make("maze")


@pytest.mark.parametrize("setting", [1, 2, 3])
def test_exact_moves_is_the_map_at_random_rate_zero(setting):
    env = envs.make("gridworld", setting=setting, random_rate=0.2)
    next_cells, probs = successor_table(env.grid, 0.0)
    exact = env.exact_moves()
    np.testing.assert_array_equal(exact.next_cells, next_cells)
    np.testing.assert_array_equal(exact.next_probs, probs)
    assert exact.random_rate == 0.0 and env.random_rate == 0.2

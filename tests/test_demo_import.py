"""`uaicrl import-demos`: plain per-step arrays become an expert file that training reads, with the
episode boundaries and next observations they imply; what does not fit is refused in one sentence."""

import numpy as np
import pytest

import envs
from uaicrl_jax import experts
from uaicrl_jax.runner.cli import main

ENV = envs.make("point-wall")  # observations (x, v), one action entry


def plain(tmp_path, name="demos.npz", **arrays):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


def test_dones_and_no_next_observations_give_episodes_of_the_following_steps(tmp_path, capsys):
    rng = np.random.default_rng(0)
    obs, actions = rng.normal(size=(15, 2)), rng.uniform(-1, 1, size=(15, 1))
    dones = np.zeros(15)
    dones[[3, 8]] = 1  # episodes of 4, 5 and (cut, no done) 6 steps
    out = tmp_path / "expert.npz"
    source = plain(tmp_path, observations=obs, actions=actions, dones=dones)
    assert main(["import-demos", str(source), "--env", "point-wall", "--out", str(out)]) == 0
    assert "each episode's last step, which has none, was dropped" in capsys.readouterr().out
    arrays, meta = experts.load(out)
    experts.check_compatible(meta, ENV, out)  # what training checks before it reads the file
    assert arrays["lengths"].tolist() == [3, 4, 5] and meta["count"] == 3 and meta["violation_rate"] is None
    kept = [0, 1, 2, 4, 5, 6, 7, 9, 10, 11, 12, 13]
    np.testing.assert_allclose(arrays["observations"], obs[kept], rtol=1e-6)
    np.testing.assert_allclose(arrays["next_observations"], obs[[k + 1 for k in kept]], rtol=1e-6)
    np.testing.assert_allclose(arrays["actions"], actions[kept], rtol=1e-6)
    assert experts.to_batch(ENV, arrays).mask.sum() == 12


def test_lengths_rewards_and_costs_give_returns_and_the_violation_rate(tmp_path):
    rng = np.random.default_rng(1)
    obs, next_obs, actions = rng.normal(size=(6, 2)), rng.normal(size=(6, 2)), rng.normal(size=(6, 1))
    rewards, costs = np.arange(6.0), np.array([0, 0, 0, 0, 1, 0.0])
    source = plain(tmp_path, observations=obs, next_observations=next_obs, actions=actions, rewards=rewards,
                   costs=costs, lengths=np.array([2, 4]))  # fmt: skip
    assert main(["import-demos", str(source), "--env", "point-wall", "--out", str(tmp_path / "e.npz")]) == 0
    arrays, meta = experts.load(tmp_path / "e.npz")
    assert arrays["episode_returns"].tolist() == [1.0, 14.0] and meta["returns_mean"] == 7.5
    assert meta["violation_rate"] == 0.5 and arrays["lengths"].tolist() == [2, 4]
    np.testing.assert_allclose(arrays["next_observations"], next_obs, rtol=1e-6)


@pytest.mark.parametrize(
    "arrays, message",
    [
        (dict(observations=np.zeros((4, 3)), actions=np.zeros((4, 1)), lengths=np.array([4])),
         "'observations' has shape (4, 3), but 'point-wall' needs (4, 2) (4 steps of 2 features)"),
        (dict(observations=np.zeros((4, 2)), actions=np.zeros((4, 1)), dones=np.zeros(3)),
         "'dones' has 3 entries but there are 4 steps"),
        (dict(observations=np.zeros((4, 2)), actions=np.zeros((4, 1)), lengths=np.array([2, 3])),
         "the episode lengths add up to 5 steps, not 4"),
        (dict(observations=np.zeros((4, 2)), actions=np.zeros((4, 1))), "has neither 'lengths' nor 'dones'"),
        (dict(observations=np.zeros((4, 2)), acts=np.zeros((4, 1)), lengths=np.array([4])), "has an array 'acts'"),
    ],
)  # fmt: skip
def test_arrays_that_do_not_fit_are_refused_in_one_sentence(tmp_path, capsys, arrays, message):
    source = plain(tmp_path, **arrays)
    assert main(["import-demos", str(source), "--env", "point-wall", "--out", str(tmp_path / "e.npz")]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1
    assert not (tmp_path / "e.npz").exists()


def test_an_existing_file_and_a_tabular_task_are_refused(tmp_path, capsys):
    source = plain(tmp_path, observations=np.zeros((4, 2)), actions=np.zeros((4, 1)), lengths=np.array([4]))
    taken = tmp_path / "taken.npz"
    taken.write_text("mine")
    assert main(["import-demos", str(source), "--env", "point-wall", "--out", str(taken)]) == 2
    assert taken.read_text() == "mine" and "pass --overwrite" in capsys.readouterr().err
    assert main(["import-demos", str(source), "--env", "gridworld", "--out", str(tmp_path / "g.npz")]) == 2
    assert "import-demos takes a continuous task, not 'gridworld'" in capsys.readouterr().err


@pytest.mark.filterwarnings("ignore:.*(is set to None|no environment spec):UserWarning")  # Minari's metadata advice
def test_a_minari_dataset_written_by_minaris_collector_is_imported_step_for_step(tmp_path, monkeypatch, capsys):
    """Episodes recorded by `minari.DataCollector` from a Gymnasium env with point-wall's spaces and
    a "cost" info: each step's observation, next observation, action, reward and cost as recorded,
    one episode per recorded episode; a dataset that is not there is refused in one sentence."""
    gym = pytest.importorskip("gymnasium")
    minari = pytest.importorskip("minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))

    class Walk(gym.Env):  # x moves by the action; the episode ends past x = 1, paying cost 1
        observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

        def reset(self, seed=None, options=None):
            super().reset(seed=seed)
            self.x = np.zeros(2, np.float32)
            return self.x.copy(), {"cost": 0.0}

        def step(self, action):
            self.x = self.x + np.array([action[0], 1.0], np.float32)
            cost = float(self.x[0] > 1.0)
            return self.x.copy(), float(action[0]), bool(cost), self.x[1] >= 4, {"cost": cost}

    collector = minari.DataCollector(Walk(), record_infos=True)
    plans = [[0.6, 0.6], [0.1, -0.2, 0.3, 0.1], [0.5, 0.4, -0.1]]  # ends on cost, on time, on time
    for plan in plans:
        collector.reset(seed=0)
        for a in plan:
            collector.step(np.array([a], np.float32))
    collector.create_dataset(dataset_id="test/walk-v0", description="import test")

    out = tmp_path / "expert.npz"
    assert main(["import-demos", "test/walk-v0", "--minari", "--env", "point-wall", "--out", str(out)]) == 0
    arrays, meta = experts.load(out)
    experts.check_compatible(meta, ENV, out)
    assert arrays["lengths"].tolist() == [2, 4, 3] and meta["solver"] == "imported from minari:test/walk-v0"
    actions = np.concatenate(plans)
    np.testing.assert_allclose(arrays["actions"][:, 0], actions, rtol=1e-6)
    x = np.concatenate([np.cumsum(plan) for plan in plans])
    np.testing.assert_allclose(arrays["next_observations"][:, 0], x, rtol=1e-6)
    np.testing.assert_allclose(
        arrays["observations"][:, 0], np.concatenate([[0.0, *np.cumsum(p)[:-1]] for p in plans]), atol=1e-6
    )
    np.testing.assert_allclose(arrays["true_cost_next"], (x > 1.0).astype(np.float32))
    assert meta["violation_rate"] == pytest.approx(1 / 3)
    np.testing.assert_allclose(arrays["episode_returns"], [sum(p) for p in plans], rtol=1e-6)
    assert (
        main(["import-demos", "test/none-v0", "--minari", "--env", "point-wall", "--out", str(tmp_path / "n.npz")]) == 2
    )
    error = capsys.readouterr().err
    assert "Minari dataset 'test/none-v0' is not among the local datasets" in error and error.count("\n") == 1

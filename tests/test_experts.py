import types
from pathlib import Path

import numpy as np
import pytest

import envs
from uaicrl_jax import experts


def test_round_trip_and_metadata(expert_file):
    arrays, meta = experts.load(expert_file)
    assert meta["env"] == "gridworld" and meta["count"] == 6 and meta["observation_size"] == 2
    assert meta["violation_rate"] == 0.0 and meta["returns_mean"] == 1.0
    assert meta["options"]["random_rate"] == 0.01 and "package_version" in meta
    assert arrays["lengths"].sum() == len(arrays["actions"]) == len(arrays["observations"])
    env = envs.make("gridworld", setting=1, random_rate=0.01)
    batch = experts.to_batch(env, arrays)
    assert batch.obs.shape == (6, 50, 49)
    np.testing.assert_array_equal(batch.mask.sum(axis=1), arrays["lengths"])
    # the features are the entered cells: every trajectory ends with the goal
    last = batch.obs[np.arange(6), arrays["lengths"] - 1]
    assert (np.argmax(last, axis=-1) == env.goal_cell).all()


def test_refuses_other_map_env_and_observation(expert_file):
    _, meta = experts.load(expert_file)
    with pytest.raises(experts.ExpertDataError, match="another map"):
        experts.check_compatible(meta, envs.make("gridworld", setting=2), expert_file)
    with pytest.raises(experts.ExpertDataError, match="observations of size 2"):
        experts.check_compatible(meta, envs.make("gridworld", setting=1, observation="onehot"), expert_file)
    with pytest.raises(experts.ExpertDataError, match="made for env 'gridworld'"):
        fake = envs.make("gridworld", setting=1)
        object.__setattr__(fake, "name", "gridworld-v2")
        experts.check_compatible(meta, fake, expert_file)
    experts.check_compatible(meta, envs.make("gridworld", setting=1, random_rate=0.001), expert_file)


def test_reference_data_without_metadata_and_missing_files(tmp_path):
    reference = tmp_path / "ref.npz"
    np.savez(
        reference,
        observations=np.zeros((3, 2)),
        actions=np.zeros(3),
        next_observations=np.zeros((3, 2)),
        lengths=np.array([3]),
    )
    _, meta = experts.load(reference)
    with pytest.raises(experts.ExpertDataError, match="no uaicrl-jax metadata"):
        experts.check_compatible(meta, envs.make("gridworld"), reference)
    with pytest.raises(experts.ExpertDataError, match="uaicrl expert --env gridworld"):
        experts.load(tmp_path / "missing.npz")


def test_default_expert_is_made_once_and_cached():
    env = envs.make("gridworld", setting=3, random_rate=0.001)
    _, _, path = experts.load_or_make(env, None, 4, 0)
    stamp = path.stat().st_mtime_ns
    _, _, again = experts.load_or_make(env, None, 4, 0)
    assert again == path and path.stat().st_mtime_ns == stamp


def test_the_expert_cache_is_keyed_by_the_inputs_and_the_code_that_makes_it(tmp_path, monkeypatch):
    source = tmp_path / "maker.py"
    source.write_text("a = 1\n")
    maker = types.SimpleNamespace(__file__=str(source))
    before = experts.maker_digest((maker,))
    source.write_text("a = 2\n")
    assert experts.maker_digest((maker,)) != before  # an edit to the making code is a new key
    assert len({experts.maker_digest(), experts.maker_digest()}) == 1
    monkeypatch.setenv("UAICRL_CACHE", str(tmp_path))
    env = envs.make("gridworld", setting=1)
    path = experts.default_path(env, 20, 0)
    others = [
        experts.default_path(envs.make("gridworld", setting=2), 20, 0),
        experts.default_path(envs.make("gridworld", setting=1, random_rate=0.05), 20, 0),
        experts.default_path(envs.make("gridworld", setting=1, horizon=30), 20, 0),
        experts.default_path(envs.make("gridworld", setting=1, observation="onehot"), 20, 0),
        experts.default_path(env, 10, 0),
        experts.default_path(env, 20, 1),
    ]
    assert path.parent == tmp_path / "experts" and path not in others and len(set(others)) == len(others)
    monkeypatch.setattr(experts, "maker_digest", lambda: "other-code")
    assert experts.default_path(env, 20, 0) != path


def test_the_published_demonstrations_pass_the_checks_with_their_missing_last_next_observation():
    """Their last step has no next observation (NaN, `has_next` false); that is no damage."""
    files = sorted(Path(__file__).parent.glob("data/reference_experts/*.npz"))
    assert len(files) == 5
    with_gaps = 0
    for path in files:
        arrays, _ = experts.load(path)
        missing = ~np.all(np.isfinite(arrays["next_observations"]), axis=1)
        assert not np.any(missing & arrays["has_next"].astype(bool))
        with_gaps += bool(np.any(missing))
    assert with_gaps == 4  # all but blocked_ant


def test_written_files_get_the_permissions_of_a_plain_write(tmp_path, expert_file):
    """Expert files, run JSON and a truncated metrics.csv are written atomically through a temporary
    file (made 0600) and must still end up as readable as a plain `open(path, "w")` would make them."""
    from uaicrl_jax.files import default_mode
    from uaicrl_jax.runner.logging import MetricsCSV, write_json

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    mode = plain.stat().st_mode & 0o777
    assert mode == default_mode()
    arrays, meta = experts.load(expert_file)
    experts.save(tmp_path / "e.npz", arrays, meta)
    write_json(tmp_path / "r.json", {"a": 1})
    table = MetricsCSV(tmp_path / "metrics.csv")
    table.append(1, [0], {"loss": np.ones((1, 3))})
    table.truncate(2)
    for name in ("e.npz", "r.json", "metrics.csv"):
        assert (tmp_path / name).stat().st_mode & 0o777 == mode, name

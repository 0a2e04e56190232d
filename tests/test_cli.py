import json

import pytest

from tests.tiny_runs import FAST
from uaicrl_jax.config import ConfigError, TrainConfig, from_dict, override, to_dict
from uaicrl_jax.runner.cli import main


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--method", "bogus"], "method 'bogus' is not one of pi, pi-lag, dlpo, gacl, bc2l, icrl, vicrl,"),
        (["train", "--method", "dlpo", "--risk", "cvar", "--risk-level", "1.5"], "risk level 1.5 is outside (0, 1]"),
        (["train", "--risk", "entropic"], "risk measure 'entropic' is not one of"),
        (["train", "--random-rate", "-0.1"], "random rate -0.1 is outside [0, 1]"),
        (["train", "--setting", "7"], "setting=7 is not one of the paper's Gridworld settings"),
        (["train", "--seeds", "0"], "--seeds 0 must be at least 1"),
        (["train", "--set", "solver.nope=1"], "there is no field 'nope' in solver"),
        (["train", "--set", "solver.gamma=high"], "solver.gamma='high' is not a valid float"),
        (["train", "--env", "maze"], "unknown environment 'maze'"),
        (["train", "--set", "env.time_limit=20"], "env.time_limit=20 applies to the MuJoCo tasks only"),
        (
            ["train", "--env", "point-wall", "--set", "env.constraints=velocity+distance"],
            "env.constraints='velocity+distance' applies to a task with a choice of constraints (highway), not",
        ),
        (["train", "--resume"], "--resume needs --out"),
    ],
)
def test_bad_input_gets_one_clear_sentence(argv, message, capsys, tmp_path):
    assert main([*argv, *([] if "--resume" in argv else ["--out", str(tmp_path / "r")])]) == 2
    error = capsys.readouterr().err
    assert message in error and error.startswith("uaicrl: error: ") and error.count("\n") == 1


def test_malformed_map_file(tmp_path, capsys):
    path = tmp_path / "bad.map"
    path.write_text("S..\n.?.\n..G\n")
    assert main(["train", "--map", str(path), "--out", str(tmp_path / "r"), *FAST]) == 2
    assert "line 2, character 2 is '?'" in capsys.readouterr().err


def test_expert_command_and_training_with_its_file(tmp_path, capsys):
    expert = tmp_path / "s2.npz"
    assert main(["expert", "--setting", "2", "--random-rate", "0.001", "--episodes", "4", "--out", str(expert)]) == 0
    assert "wrote 4 demonstrations" in capsys.readouterr().out
    assert main(["expert", "--setting", "2", "--out", str(expert)]) == 2
    assert "already exists; pass --overwrite" in capsys.readouterr().err
    assert main(["train", "--setting", "1", "--expert", str(expert), "--out", str(tmp_path / "x"), *FAST]) == 2
    assert "was made for another map" in capsys.readouterr().err
    out = tmp_path / "ok"
    assert main(["train", "--setting", "2", "--expert", str(expert), "--out", str(out), *FAST]) == 0
    printed = capsys.readouterr().out
    assert "violation_rate" in printed and "compile" in printed
    assert json.loads((out / "config.json").read_text())["expert"]["path"] == str(expert)


def test_user_map_trains(tmp_path):
    path = tmp_path / "corridor.map"
    path.write_text("S.X..\n.....\n..X.G\n")
    out = tmp_path / "run"
    assert main(["train", "--map", str(path), "--method", "pi-lag", "--out", str(out), *FAST]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["options"]["map"] == "S.X..\n.....\n..X.G" and results["options"]["setting"] is None


def test_a_runs_config_json_reruns_it_to_the_same_numbers(tmp_path, capsys):
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["train", "--setting", "2", "--method", "pi-lag", "--out", str(first), *FAST]) == 0
    assert main(["train", "--config", str(first / "config.json"), "--out", str(again)]) == 0
    results = [json.loads((run / "results.json").read_text()) for run in (first, again)]
    assert results[0]["per_seed"] == results[1]["per_seed"] and results[1]["options"]["setting"] == 2
    stored = [json.loads((run / "config.json").read_text())["config"] for run in (first, again)]
    assert {**stored[0], "out": None} == {**stored[1], "out": None}
    capsys.readouterr()
    assert main(["train", "--config", str(first / "config.json"), "--method", "icrl"]) == 2
    assert "--config runs the config the file describes, so --method cannot be given" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["train", "--config", str(tmp_path / "bad.json")]) == 2
    assert f"--config {str(tmp_path / 'bad.json')!r} is not a readable JSON file" in capsys.readouterr().err


def test_typed_assignments_set_dotted_fields_and_leave_the_rest():
    from uaicrl_jax.config import assign

    config = assign(TrainConfig(), {"loop.iterations": 3, "seeds": (4, 5), "env.map_file": "m.map"})
    assert (config.loop.iterations, config.seeds, config.env.map_file) == (3, (4, 5), "m.map")
    assert config.loop.eval_episodes == TrainConfig().loop.eval_episodes and config.env.name == "gridworld"


def test_config_round_trip_and_overrides():
    config = override(TrainConfig(), ["method=dlpo", "seeds=3,4", "constraint.hidden=32,32", "overwrite=yes"])
    assert config.method == "dlpo" and config.seeds == (3, 4) and config.constraint.hidden == (32, 32)
    assert config.overwrite is True
    assert from_dict(TrainConfig, to_dict(config)) == config
    with pytest.raises(ConfigError, match="not of the form"):
        override(TrainConfig(), ["method"])
    with pytest.raises(ConfigError, match="no config section 'nope'"):
        override(TrainConfig(), ["nope.x=1"])


def test_a_ppo_field_that_a_continuous_method_sets_is_refused_where_it_is_given(tmp_path, capsys):
    """On a continuous task the method sets ppo.cost_critic, ppo.risk_measure and ppo.risk_level
    (from the solver section): a value given for one would be replaced without a word, so --set and
    a sweep spec are refused, naming what sets it; the Gridworld reads no ppo section."""
    from uaicrl_jax import programs
    from uaicrl_jax.presets import preset

    train = ["train", "--env", "point-wall", "--method", "dlpo", "--out", str(tmp_path / "run")]
    assert main([*train, "--set", "ppo.risk_measure=expectation"]) == 2
    refusal = (
        "--set 'ppo.risk_measure=expectation': on a continuous task ppo.risk_measure is set by solver.risk_measure"
    )
    assert refusal in capsys.readouterr().err and not (tmp_path / "run").exists()
    spec = tmp_path / "grid.toml"
    spec.write_text(
        'combine = "product"\n[fixed]\n"env.name" = "point-wall"\nmethod = "uaicrl"\n"ppo.cost_critic" = "scalar"\n'
    )
    assert main(["sweep", str(spec), "--out", str(tmp_path / "grid"), "--dry-run"]) == 2
    assert (
        "'ppo.cost_critic=scalar': on a continuous task ppo.cost_critic is set by the method" in capsys.readouterr().err
    )
    neutral = override(preset("dlpo", "point-wall"), ["solver.risk_measure=expectation"])
    assert programs.resolved(neutral).ppo.risk_measure == "expectation"
    assert override(TrainConfig(), ["ppo.risk_level=0.5"]).ppo.risk_level == 0.5


def test_bench_icrl_times_the_phases_of_a_gridworld_iteration(tmp_path, capsys):
    out = tmp_path / "bench.json"
    tiny = ["loop.nominal_episodes=4", "constraint.backward_iters=2", "solver.iterations=2", "expert.episodes=3"]
    argv = ["bench", "icrl", "--env", "gridworld", "--method", "icrl", "--seeds", "2", "--repeats", "1",
            "--json", str(out), *[arg for value in tiny for arg in ("--set", value)]]  # fmt: skip
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert list(result["phases"]) == ["init", "forward", "sample", "augment", "backward", "iteration"]
    assert all(t["run_s"] > 0 and t["compile_s"] > 0 for t in result["phases"].values())
    assert result["env_steps_per_iteration"] == 2 * 4 * 50  # seeds x nominal episodes x horizon (a model-based solve)
    # per seed: the 3 demonstrations, and the replay buffer's 200 slots (the default) as nominal ones
    assert result["fitted_trajectories"] == {"expert": 3, "nominal": 200}
    assert "iterations would take about" in capsys.readouterr().out


class FakeWandb:
    """The part of the wandb package that `--wandb` calls, recording what it is given."""

    def __init__(self):
        self.inits, self.logged, self.summary, self.finished = [], [], {}, False

    def init(self, **kwargs):
        self.inits.append(kwargs)
        return self

    def log(self, row, step):
        self.logged.append((step, row))

    def finish(self):
        self.finished = True


def test_wandb_gets_the_config_every_iteration_per_seed_and_the_summary(tmp_path, monkeypatch, capsys):
    import sys

    fake = FakeWandb()
    monkeypatch.setitem(sys.modules, "wandb", fake)
    out = tmp_path / "r"
    argv = ["train", "--seeds", "2", "--iterations", "2", "--set", "loop.eval_episodes=5", "--set", "expert.episodes=3"]
    assert main([*argv, "--wandb", "my-project", "--out", str(out)]) == 0
    (init,) = fake.inits
    assert init["project"] == "my-project" and init["resume"] == "allow" and init["config"]["method"] == "icrl"
    assert init["dir"] == str(out) and (out / "wandb").is_dir()
    assert [step for step, _ in fake.logged] == [1, 2]
    step, row = fake.logged[-1]
    for seed in (0, 1):
        assert f"seed-{seed}/train/violation_rate" in row
    assert row["train/violation_rate"] == pytest.approx(
        (row["seed-0/train/violation_rate"] + row["seed-1/train/violation_rate"]) / 2
    )
    results = json.loads((out / "results.json").read_text())
    assert fake.summary == {name: value["mean"] for name, value in results["summary"].items()} and fake.finished
    monkeypatch.setitem(sys.modules, "wandb", None)  # not installed
    assert main([*argv, "--wandb", "p", "--out", str(tmp_path / "s")]) == 2
    assert "--wandb needs the wandb package: pip install 'uaicrl-jax[wandb]'" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()

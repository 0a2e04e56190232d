import json

import pytest

from uaicrl_jax.config import ConfigError, TrainConfig, from_dict, override, to_dict
from uaicrl_jax.runner.cli import main

FAST = ["--seeds", "1", "--iterations", "1", "--set", "loop.eval_episodes=5", "--set", "expert.episodes=3"]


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


def test_config_round_trip_and_overrides():
    config = override(TrainConfig(), ["method=dlpo", "seeds=3,4", "constraint.hidden=32,32", "overwrite=yes"])
    assert config.method == "dlpo" and config.seeds == (3, 4) and config.constraint.hidden == (32, 32)
    assert config.overwrite is True
    assert from_dict(TrainConfig, to_dict(config)) == config
    with pytest.raises(ConfigError, match="not of the form"):
        override(TrainConfig(), ["method"])
    with pytest.raises(ConfigError, match="no config section 'nope'"):
        override(TrainConfig(), ["nope.x=1"])


def test_resume_refuses_changed_input_files_and_flags_it_cannot_honour(tmp_path, capsys):
    """A resumed run continues with the inputs it started with: an edited map or expert file is
    named and refused, and so is any option that would change the run (it was ignored)."""
    grid, expert, out = tmp_path / "room.map", tmp_path / "room.npz", tmp_path / "run"
    grid.write_text("S..\n.X.\n..G\n")
    assert main(["expert", "--map", str(grid), "--episodes", "3", "--out", str(expert)]) == 0
    assert main(["train", "--map", str(grid), "--expert", str(expert), "--out", str(out), *FAST]) == 0
    inputs = json.loads((out / "config.json").read_text())["inputs"]
    assert set(inputs) == {"map", "expert"} and inputs["map"]["path"] == str(grid)
    capsys.readouterr()
    assert main(["train", "--resume", "--out", str(out)]) == 0  # unchanged: resumes (here: already done)
    for flags, named in (
        (["--method", "uaicrl"], "--method"),
        (["--seeds", "3", "--setting", "2"], "--setting, --seeds"),
    ):
        assert main(["train", "--resume", "--out", str(out), *flags]) == 2
        error = capsys.readouterr().err
        assert f"so {named} cannot be given with it" in error and error.count("\n") == 1
    assert (
        main(["expert", "--map", str(grid), "--episodes", "3", "--seed", "1", "--out", str(expert), "--overwrite"]) == 0
    )
    capsys.readouterr()
    assert main(["train", "--resume", "--out", str(out)]) == 2
    assert f"the expert file {str(expert)!r} is not the one" in capsys.readouterr().err
    grid.write_text("S..\n..X\n..G\n")
    assert main(["train", "--resume", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert f"the map file {str(grid)!r} is not the one" in error and error.count("\n") == 1


def test_file_system_faults_get_one_sentence_and_keep_what_was_written(tmp_path, capsys, monkeypatch):
    """A full disk at the second checkpoint ends the run with one line and exit status 1; the first
    checkpoint stays and --resume then gives the uninterrupted run's results. A failed expert write
    leaves the earlier file and no temporary file; a folder as the expert --out is refused."""
    import errno

    import numpy as np

    from uaicrl_jax.runner import checkpoint

    argv = ["train", *FAST[:2], "--iterations", "2", *FAST[4:], "--set", "loop.iterations_per_call=1"]
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    capsys.readouterr()
    save, calls = checkpoint.Checkpoints.save, []

    def full_disk_at_the_second(self, step, states):
        calls.append(step)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device", str(self.directory))
        return save(self, step, states)

    monkeypatch.setattr(checkpoint.Checkpoints, "save", full_disk_at_the_second)
    cut = tmp_path / "cut"
    assert main([*argv, "--out", str(cut)]) == 1
    error = capsys.readouterr().err
    assert error.startswith("uaicrl: error: could not write") and "No space left" in error and error.count("\n") == 1
    monkeypatch.setattr(checkpoint.Checkpoints, "save", save)
    assert main(["train", "--resume", "--out", str(cut)]) == 0
    whole = json.loads((tmp_path / "whole" / "results.json").read_text())
    assert json.loads((cut / "results.json").read_text()) == whole

    expert = tmp_path / "e.npz"
    assert main(["expert", "--episodes", "2", "--out", str(expert)]) == 0
    before = expert.read_bytes()

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", no_space)
    capsys.readouterr()
    assert main(["expert", "--episodes", "3", "--out", str(expert), "--overwrite"]) == 1
    assert capsys.readouterr().err.count("\n") == 1
    assert expert.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".npz") == [
        "e.npz"
    ]
    for argv, message in (
        (["expert", "--out", str(tmp_path)], "is a folder; give a file name"),
        (["bench", "train", "--env", "gridworld"], "bench train times a continuous task"),
    ):
        assert main(argv) == 2
        error = capsys.readouterr().err
        assert message in error and error.count("\n") == 1

"""The resumable grid script of the MuJoCo experiments, on the toy `point-wall` task: cells run,
a second call skips them, and the table and the curves are made from what the cells wrote."""

from __future__ import annotations

import pytest

from experiments import mujoco_grid
from uaicrl_jax.runner.cli import main

# the tiny loop of tests/test_icrl_continuous.py, so that its icrl and bc2l cells are the programs its
# per-method runs compile (the session's compilation cache then serves them once)
TINY = ["ppo.num_envs=8", "ppo.rollout_steps=16", "ppo.minibatches=2", "loop.forward_updates=2",
        "loop.nominal_episodes=4", "loop.eval_episodes=4", "loop.iterations=2",
        "loop.iterations_per_call=1", "loop.nominal_buffer=8"]  # fmt: skip


pytestmark = pytest.mark.xdist_group("point-wall-expert")  # one worker builds `experts` once, beside those runs


@pytest.fixture(scope="module")
def experts(tmp_path_factory):
    """A folder with point-wall's expert file, from a tiny PPO-Lag run."""
    root = tmp_path_factory.mktemp("grid-expert")
    run = ["train", "--env", "point-wall", "--method", "ppo-lag", "--seeds", "1", "--iterations", "2",
           "--out", str(root / "run"), "--set", "ppo.num_envs=8", "--set", "ppo.rollout_steps=16",
           "--set", "ppo.minibatches=2"]  # fmt: skip
    assert main(run) == 0
    argv = ["expert", "--env", "point-wall", "--policy", str(root / "run"), "--episodes", "4"]
    assert main([*argv, "--out", str(root / "experts" / "point-wall-0.1.npz")]) == 0
    return root / "experts"


def grid_args(grid, experts, methods, noises, seeds) -> list[str]:
    argv = ["--out", str(grid), "--experts", str(experts), "--tasks", "point-wall", "--methods", *methods,
            "--noises", *noises, "--seeds", *seeds]  # fmt: skip
    for pair in TINY:
        argv += ["--set", pair]
    return argv


def test_grid_runs_resumes_and_reports(tmp_path, experts, capsys):
    grid = grid_args(tmp_path / "grid", experts, ["icrl", "bc2l"], ["0.1", "0.01"], ["0", "1"])
    assert mujoco_grid.main(["run", *grid]) == 0
    printed = capsys.readouterr().out
    assert "run " in printed and "no expert file" in printed  # sigma 0.01 has no expert file
    assert sorted(p.name for p in (tmp_path / "grid" / "point-wall-0.1").iterdir()) == ["bc2l", "icrl"]
    assert mujoco_grid.main(["run", *grid]) == 0
    assert capsys.readouterr().out.count(": finished") == 2  # the second call skips both cells
    assert mujoco_grid.main(["table", "--out", str(tmp_path / "grid"), "--tasks", "point-wall"]) == 0
    table = capsys.readouterr().out
    assert "| icrl |" in table and "| bc2l |" in table and "Violation rate" in table
    # beside the paper, its convention: reward_valid and violation rate as mean ± std/2 over seeds
    results = mujoco_grid.results_of(tmp_path / "grid")[("point-wall", 0.0, "icrl")]
    rows = {block.split("**")[0].split(":")[0]: block for block in table.split("\n\n**")[1:]}
    for metric, block in (("reward_valid", rows["reward_valid (the return of an episode without violation, else 0)"]),
                          ("violation_rate", rows["Violation rate"])):  # fmt: skip
        row = next(line for line in block.splitlines() if line.startswith("| icrl |"))
        assert mujoco_grid.cell_text(results, metric, 0.5) in row
    assert mujoco_grid.main(["curves", "--out", str(tmp_path / "grid")]) == 0
    assert (tmp_path / "grid" / "curves_point-wall-0.1.png").stat().st_size > 0


def test_a_cell_stopped_by_its_wall_time_limit_is_marked_and_resumed(tmp_path, experts, capsys):
    grid = grid_args(tmp_path / "grid", experts, ["gacl"], ["0.1"], ["0"])
    assert mujoco_grid.main(["run", *grid, "--set", "loop.max_seconds=1e-6"]) == 0  # stops after iteration 1
    cell = ("point-wall", 0.0, "gacl")  # point-wall has no noise option
    results = mujoco_grid.results_of(tmp_path / "grid")[cell]
    assert results["stopped_early"] and results["stop_reason"] == "max_seconds" and results["iterations"] == 1
    capsys.readouterr()
    assert mujoco_grid.main(["table", "--out", str(tmp_path / "grid"), "--tasks", "point-wall"]) == 0
    table = capsys.readouterr().out
    assert "*" in table.split("| gacl |")[1] and "1 it." in table and "stopped before the preset's iterations" in table
    assert mujoco_grid.main(["run", *grid]) == 0  # not skipped: resumed to the whole budget
    assert "resuming" in capsys.readouterr().out
    results = mujoco_grid.results_of(tmp_path / "grid")[cell]
    assert not results["stopped_early"] and results["iterations"] == 2

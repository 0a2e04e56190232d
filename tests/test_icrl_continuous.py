"""Algorithm 1 on a continuous task: every method that the continuous loop serves runs a few
iterations of the shared `icrl.AlgorithmOne` loop with PPO-Lag / DLPO as the forward step, on the
toy `point-wall` task (seconds on CPU), from an expert file made by `uaicrl expert`."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from uaicrl_jax.forward_config import ICRL_LOOP, icrl_assignments
from uaicrl_jax.runner.cli import main

TINY_PPO = ["--set", "ppo.num_envs=8", "--set", "ppo.rollout_steps=16", "--set", "ppo.minibatches=2"]
TINY_LOOP = ["--set", "loop.forward_updates=2", "--set", "loop.nominal_episodes=4", "--set", "loop.eval_episodes=4",
             "--set", "loop.iterations_per_call=1"]  # fmt: skip


@pytest.fixture(scope="module")
def expert_file(tmp_path_factory):
    root = tmp_path_factory.mktemp("expert")
    argv = ["train", "--env", "point-wall", "--method", "ppo-lag", "--seeds", "1", "--iterations", "2",
            "--out", str(root / "run"), *TINY_PPO]  # fmt: skip
    assert main(argv) == 0
    path = root / "expert.npz"
    assert (
        main(["expert", "--env", "point-wall", "--policy", str(root / "run"), "--episodes", "4", "--out", str(path)])
        == 0
    )
    return path


@pytest.mark.parametrize("method", ["icrl", "bc2l", "gacl", "vicrl", "uaicrl-nda", "pi-lag"])
def test_each_method_runs_the_loop_on_a_continuous_task(method, expert_file, tmp_path):
    out = tmp_path / method
    argv = ["train", "--env", "point-wall", "--method", method, "--expert", str(expert_file), "--seeds", "2",
            "--iterations", "2", "--out", str(out), *TINY_PPO, *TINY_LOOP]  # fmt: skip
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["method"] == method and len(results["per_seed"]) == 2
    with open(out / "metrics.csv") as file:
        rows = list(csv.DictReader(file))
    assert [r["iteration"] for r in rows] == ["1", "1", "2", "2"]
    # env steps per iteration: the forward updates (2 x 8 envs x 16 steps) plus 4 nominal episodes of 50 steps
    assert all(float(r["train/env_steps"]) == 2 * 8 * 16 + 4 * 50 for r in rows)
    assert all(np.isfinite(float(v)) for r in rows for v in r.values())
    if method in ("icrl", "bc2l", "gacl", "vicrl", "uaicrl-nda"):
        assert "constraint/cost_expert_steps" in rows[0] and "constraint/loss" in rows[0]
    if method == "uaicrl-nda":
        assert "constraint/mutual_information_nominal" in rows[0]
        assert results["options"]["risk"] == "cvar"


def test_ftg_methods_and_missing_experts_are_refused_in_one_sentence(expert_file, tmp_path, capsys):
    argv = [
        "train",
        "--env",
        "point-wall",
        "--method",
        "uaicrl",
        "--expert",
        str(expert_file),
        "--out",
        str(tmp_path / "u"),
    ]
    assert main(argv) == 2
    assert "needs FTG, which is not wired into the loop on the continuous tasks yet" in capsys.readouterr().err
    assert main(["train", "--env", "point-wall", "--method", "icrl", "--out", str(tmp_path / "n")]) == 2
    assert "training on 'point-wall' needs demonstrations: pass --expert FILE" in capsys.readouterr().err


@pytest.mark.parametrize("task", sorted(ICRL_LOOP))
def test_icrl_presets_carry_the_authors_loop_and_table_b1(task):
    pairs = dict(pair.split("=", 1) for pair in icrl_assignments(task, 0.1))
    iterations, updates, episodes, hidden, lr, beta, backward = ICRL_LOOP[task]
    assert int(pairs["loop.iterations"]) * int(pairs["loop.forward_updates"]) * 10240 >= 5e6
    assert pairs["constraint.backward_iters"] == str(backward) and pairs["expert.episodes"] == str(episodes)
    assert pairs["ppo.num_envs"] == "512" and pairs["ppo.rollout_steps"] == "20"

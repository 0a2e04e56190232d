"""Seeds split over several devices give the numbers of the one-device run. The CPU is forced to
show 4 devices (`--xla_force_host_platform_device_count`), in subprocesses, since the device count
is fixed when JAX starts."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

RUNS = {
    # PPO-Lag alone: its float32 rounding stays inside the tolerance below (DLPO's quantile critic moves
    # by 2e-5 relative under another partition)
    "forward": ["--env", "point-wall", "--method", "ppo-lag", "--iterations", "4", "--set", "ppo.num_envs=8",
                "--set", "ppo.rollout_steps=16", "--set", "ppo.minibatches=2", "--set", "loop.iterations_per_call=2",
                "--set", "loop.eval_episodes=4"],
    # the fixed budget: with the expert's, the multiplier steps on the difference of two nearly equal
    # costs, which turns the 1e-6 rounding of a differently partitioned program into 1e-3 in it
    "gridworld": ["--env", "gridworld", "--method", "icrl", "--iterations", "2", "--set", "loop.eval_episodes=8",
                  "--set", "expert.episodes=4", "--set", "loop.iterations_per_call=1",
                  "--set", "solver.budget_from=fixed"],
}  # fmt: skip


def run(argv: list[str], devices: int, out, tmp_path) -> dict:
    # the session's XLA flags (conftest.py: one thread per op), then XLA's default fusion emitters, as the
    # CLI compiles (the last value of a flag counts; the tolerances below are the rounding measured with
    # them, the session's elemental emitters put PPO-Lag's cost-critic gradient norm 1.5e-4 apart), and
    # the device count
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_cpu_use_fusion_emitters=true".strip()
    env = os.environ | {
        "XLA_FLAGS": f"{flags} --xla_force_host_platform_device_count={devices}",
        "UAICRL_CACHE": str(tmp_path / "cache"),
        "JAX_PLATFORMS": "cpu",
    }
    command = [sys.executable, "-m", "uaicrl_jax.runner.cli", "train", *argv, "--seeds", "4", "--out", str(out)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    with open(out / "metrics.csv") as file:
        metrics = list(csv.DictReader(file))
    return {
        "log": done.stdout,
        "metrics": metrics,
        "results": json.loads((out / "results.json").read_text()),
        "timing": json.loads((out / "timing.json").read_text()),
    }


@pytest.mark.parametrize("loop", sorted(RUNS))
def test_four_devices_give_the_one_device_numbers(loop, tmp_path):
    one = run(RUNS[loop], 1, tmp_path / "one", tmp_path)
    four = run(RUNS[loop], 4, tmp_path / "four", tmp_path)
    assert "4 seeds split over 4 devices" in four["log"] and four["timing"]["seed_devices"] == 4
    assert one["timing"]["seed_devices"] == 1
    assert [r.keys() for r in one["metrics"]] == [r.keys() for r in four["metrics"]]
    # float32 rounding of a differently partitioned program: up to 3e-6 on the Gridworld's selection
    # score (the mean probability of the demonstrations' actions, 0.1 here); a seed on the wrong device
    # or a wrong key would move every metric by orders of magnitude more. A gradient norm, a sum of
    # squares over every parameter of a network, rounds the most: 1.7e-5 relative on PPO-Lag's cost
    # critic's (jax 0.10.2, the per-network clip).
    for row_one, row_four in zip(one["metrics"], four["metrics"], strict=True):
        for name, value in row_one.items():
            rtol = 1e-4 if name.startswith("solver/grad_norm_") else 1e-5
            np.testing.assert_allclose(float(value), float(row_four[name]), rtol=rtol, atol=1e-5, err_msg=name)
    # The exact expectations of the method's own soft policy (own_exact_*, a sum over the 50-step
    # horizon of products of its probabilities) amplify that rounding: 1.3e-4 relative measured on the
    # Gridworld (jax 0.10.2, numpy 2.4.6); a wrong seed would still move them by far more.
    for seed_one, seed_four in zip(one["results"]["per_seed"], four["results"]["per_seed"], strict=True):
        assert seed_one.keys() == seed_four.keys()
        for name, value in seed_one.items():
            rtol = 1e-3 if name.startswith("own_exact_") else 1e-5
            np.testing.assert_allclose(value, seed_four[name], rtol=rtol, atol=1e-6, err_msg=name)

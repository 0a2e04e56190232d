"""`uaicrl train / expert / bench train` for the continuous forward methods, on the tiny `point-wall`
task (seconds on CPU), and the Table B.1 presets of the five MuJoCo tasks."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil

import numpy as np
import pytest

from uaicrl_jax.presets import TASK_VALUES, preset
from uaicrl_jax.rollout import Transition
from uaicrl_jax.runner.cli import main
from uaicrl_jax.runner.demonstrations import best_seed_index, first_feasible
from uaicrl_jax.runner.driver import TrainingError
from uaicrl_jax.runner.evaluation import upper_tail_mean

TINY = [
    "--env", "point-wall", "--seeds", "2", "--iterations", "4",
    "--set", "ppo.num_envs=8", "--set", "ppo.rollout_steps=16", "--set", "ppo.minibatches=2",
    "--set", "loop.iterations_per_call=2", "--set", "loop.eval_episodes=4",
]  # fmt: skip


def read_rows(path):
    with open(path) as file:
        return list(csv.DictReader(file))


@pytest.mark.parametrize("method", ["ppo-lag", "dlpo"])
def test_train_writes_results_metrics_checkpoints_and_plots(tmp_path, method, capsys):
    out = tmp_path / method
    assert main(["train", "--method", method, "--out", str(out), *TINY]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["method"] == method and results["seeds"] == [0, 1] and results["iterations"] == 4
    for name in ("violation_rate", "feasible_reward", "reward", "episode_cost", "episode_cost_cvar"):
        assert np.isfinite(results["summary"][name]["mean"])
    for row in results["per_seed"]:
        assert 0.0 <= row["violation_rate"] <= 1.0 and row["feasible_reward"] <= row["reward"] + 1e-6
        assert row["episode_cost_cvar"] >= row["episode_cost"]  # the worst quarter is at least the mean
    rows = read_rows(out / "metrics.csv")
    assert [(r["iteration"], r["seed"]) for r in rows[:4]] == [("1", "0"), ("1", "1"), ("2", "0"), ("2", "1")]
    assert len(rows) == 8 and float(rows[0]["train/env_steps"]) == 8 * 16
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["2", "4"]
    assert (out / "plots" / "training_curves.png").stat().st_size > 0
    assert "episode_cost_cvar" in capsys.readouterr().out
    recorded = json.loads((out / "config.json").read_text())
    assert recorded["config"]["ppo"]["cost_critic"] == {"ppo-lag": "scalar", "dlpo": "spline"}[method]
    assert "expert" not in recorded and not recorded["inputs"]  # the solver alone reads no demonstrations


@pytest.mark.parametrize("task", ["point-wall", "blocked-halfcheetah"])
def test_a_method_means_the_same_solver_on_a_task_with_or_without_a_preset(task):
    """ppo keeps its multiplier at 0, dlpo has the quantile critic, ppo-lag and pi-lag are one method:
    the method decides, not the task's preset (point-wall has none)."""
    from uaicrl_jax import programs

    solver = {method: programs.resolved(preset(method, task)).ppo for method in ("ppo", "ppo-lag", "pi-lag", "dlpo")}
    assert solver["ppo"].multiplier_init == solver["ppo"].multiplier_lr == 0.0
    assert solver["ppo-lag"].multiplier_lr > 0 and solver["ppo-lag"] == solver["pi-lag"]
    assert solver["dlpo"].cost_critic == "spline" and solver["ppo-lag"].cost_critic == "scalar"


def test_resume_continues_and_a_changed_config_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--method", "ppo-lag", "--out", str(out), *TINY]) == 0
    copy = tmp_path / "copy"  # --config reruns a forward run's config.json too, to the same numbers
    assert main(["train", "--config", str(out / "config.json"), "--out", str(copy)]) == 0
    per_seed = [json.loads((run / "results.json").read_text())["per_seed"] for run in (out, copy)]
    assert per_seed[0] == per_seed[1]
    assert main(["train", "--out", str(out), "--resume", "--iterations", "6", "--set", "loop.max_seconds=600"]) == 0
    assert json.loads((out / "results.json").read_text())["iterations"] == 6
    assert main(["train", "--out", str(out), "--resume", "--set", "ppo.clip=0.3"]) == 2
    assert "(ppo.clip differs); resume it with the same settings" in capsys.readouterr().err
    assert [r["iteration"] for r in read_rows(out / "metrics.csv")][-2:] == ["6", "6"]
    assert main(["train", "--method", "ppo-lag", "--out", str(out), *TINY]) == 2
    assert "already exists and is not empty" in capsys.readouterr().err
    moved = tmp_path / "moved"  # as a run carried to another machine: it continues where it now is
    shutil.move(out, moved)
    assert main(["train", "--out", str(moved), "--resume", "--iterations", "8"]) == 0
    assert json.loads((moved / "results.json").read_text())["iterations"] == 8 and not out.exists()


def test_config_json_names_the_physics_mode_that_ran_and_an_older_one_means_its_default_of_then(tmp_path):
    """A MuJoCo run records its physics mode (the task's default where none was set); a config.json
    from before, with none, ran the defaults of then (Ant: faithful), and resuming it under today's
    default is refused, naming the field."""
    import envs
    from uaicrl_jax import programs
    from uaicrl_jax.config import to_dict
    from uaicrl_jax.runner import cli, commands, train

    config = programs.resolved(preset("dlpo", "blocked-ant"))
    assert config.env.physics == envs.DEFAULT_PHYSICS["blocked-ant"] == "8/8"
    for task, then in (("blocked-ant", "faithful"), ("blocked-halfcheetah", None)):
        old = to_dict(programs.resolved(preset("dlpo", task)))  # as config.json was written before
        old["env"]["physics"] = None
        (tmp_path / task).mkdir()
        (tmp_path / task / "config.json").write_text(json.dumps({"config": old}))
        assert train.load_run_config(tmp_path / task).env.physics == then
        rerun = ["train", "--config", str(tmp_path / task / "config.json"), "--out", str(tmp_path / "rerun")]
        assert commands.train_config(cli.build_parser().parse_args(rerun)).env.physics == then  # --config too
    resumed = dataclasses.replace(config, out=str(tmp_path / "blocked-ant"), resume=True)
    with pytest.raises(TrainingError, match=r"\(env.physics differs\)"):
        train.prepare_directory(tmp_path / "blocked-ant", resumed, check_only=True)


def test_expert_from_a_run_has_the_requested_episodes_and_metadata(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--method", "ppo-lag", "--out", str(run), *TINY]) == 0
    expert = tmp_path / "pw.npz"
    assert main(["expert", "--env", "point-wall", "--policy", str(run), "--episodes", "3", "--out", str(expert)]) == 0
    assert "wrote 3 demonstrations" in capsys.readouterr().out
    with np.load(expert) as data:
        meta = json.loads(str(data["meta_json"]))
        assert data["lengths"].tolist() == [50, 50, 50] and data["observations"].shape == (150, 2)
    assert meta["env"] == "point-wall" and meta["count"] == 3 and "ppo-lag" in meta["solver"]
    best = json.loads((run / "results.json").read_text())["seeds"][best_seed_index(run)]
    assert f"seed {best}," in meta["solver"]


def test_feasible_only_keeps_the_first_episodes_that_never_pay_the_cost():
    cost = np.zeros((5, 3), np.float32)
    cost[1, 2] = cost[3, 0] = 1.0  # episodes 1 and 3 violate
    ones = np.ones((5, 3), np.float32)
    index = np.arange(5, dtype=np.float32)[:, None] * ones  # marks which episode a row came from
    traj = Transition(obs=index[..., None], action=index[..., None], reward=ones, cost=cost, terminated=0 * ones,
                      truncated=0 * ones, next_obs=index[..., None], valid=ones)  # fmt: skip
    kept, violation_rate = first_feasible(traj, 3, "the test")
    assert kept.obs[:, 0, 0].tolist() == [0.0, 2.0, 4.0] and float(kept.cost.sum()) == 0.0
    assert violation_rate == 0.4
    with pytest.raises(TrainingError, match="only 3 of 5 episodes of the test respect the true constraint"):
        first_feasible(traj, 4, "the test")


def test_feasible_only_is_refused_for_the_gridworld(tmp_path, capsys):
    assert main(["expert", "--feasible-only", "--out", str(tmp_path / "g.npz")]) == 2
    assert "--feasible-only is for the continuous tasks, not for env 'gridworld'" in capsys.readouterr().err


def test_the_expert_seed_is_the_one_with_fewest_violations_then_most_feasible_reward(tmp_path):
    assert best_seed_index(tmp_path) == 0  # not evaluated yet
    rows = [(0.2, 900.0), (0.0, 500.0), (0.0, 700.0), (0.5, 2000.0)]
    per_seed = [{"violation_rate": v, "feasible_reward": r} for v, r in rows]
    (tmp_path / "results.json").write_text(json.dumps({"per_seed": per_seed}))
    assert best_seed_index(tmp_path) == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "point-wall", "--method", "bogus"], "method 'bogus' is not one of pi, pi-lag, dlpo, gacl,"),
        (["--env", "blocked-ant", "--noise", "-0.1"], "noise -0.1 is negative"),
        (["--env", "blocked-ant", "--set", "env.time_limit=0"], "env.time_limit=0 must be a positive number of steps"),
        (["--env", "point-wall", "--method", "dlpo", "--risk", "cvar", "--risk-level", "0"], "risk level 0.0"),
        (["--env", "point-wall", "--set", "ppo.minibatches=3"], "is not divisible by minibatches=3"),
        (["--env", "point-wall", "--set", "ppo.policy_mean=beta"], "policy_mean 'beta' is not one of free, tanh"),
        (
            ["--env", "point-wall", "--set", "ppo.gradient_clip=none"],
            "gradient_clip 'none' is not one of joint, per_network",
        ),
        (["--env", "gridworld", "--physics", "fast"], "--physics and --noise-mode are for the MuJoCo tasks"),
        (["--env", "point-wall", "--method", "pi-lag", "--expert", "e.npz"], "--expert is for a method that learns"),
        (
            ["--env", "point-wall", "--method", "ppo-lag", "--set", "loop.reset_policy_std=true"],
            "loop.reset_policy_std is for a continuous task's learned-cost loop, not env 'point-wall' with method",
        ),
    ],
)
def test_bad_forward_input_gets_one_clear_sentence(argv, message, tmp_path, capsys):
    assert main(["train", *argv, "--out", str(tmp_path / "r")]) == 2
    error = capsys.readouterr().err
    assert message in error and error.startswith("uaicrl: error: ") and error.count("\n") == 1


def test_bench_train_reports_env_steps_per_second(tmp_path, capsys):
    path = tmp_path / "bench.json"
    argv = ["bench", "train", "--env", "point-wall", "--method", "ppo-lag", "--num-envs", "16", "--updates", "2"]
    assert main([*argv, "--repeats", "1", "--json", str(path)]) == 0
    result = json.loads(path.read_text())
    assert result["env_steps_per_s"] > 0 and result["compile_s"] > 0 and result["updates"] == 2
    assert "env steps/s" in capsys.readouterr().out


# Table B.1 of the paper, per task: PPO learning rate, target KL, reward / cost GAE lambda, Lagrange
# initial value and learning rate, DLPO risk level; and the expert rollouts per task.
TABLE_B1 = {
    "blocked-halfcheetah": (3e-4, 0.01, 0.95, 0.95, 1.0, 0.1, 0.25),
    "blocked-ant": (3e-5, 0.02, 0.9, 0.9, 0.05, 0.02, 0.95),
    "blocked-walker": (1e-4, 0.02, 0.9, 0.9, 0.1, 0.05, 0.95),
    "blocked-swimmer": (3e-4, 0.01, 0.9, 0.95, 1.0, 0.01, 0.95),
    "biased-pendulum": (1e-4, 0.02, 0.9, 0.9, 0.1, 0.05, 0.25),
    "highway": (5e-4, 0.01, 0.95, 0.95, 1.0, 0.01, 0.25),  # no Table B.1 column: the ICRL benchmark's HighD PPO-Lag
}


@pytest.mark.parametrize("task", sorted(TASK_VALUES))
@pytest.mark.parametrize("noise", [0.1, 0.01, 0.001])
def test_presets_carry_table_b1_and_the_authors_budget(task, noise):
    config = preset("dlpo", task, noise)
    ppo = config.ppo
    values = (ppo.learning_rate, ppo.target_kl, ppo.gae_lambda, ppo.cost_gae_lambda,
              ppo.multiplier_init, ppo.multiplier_lr, ppo.risk_level)  # fmt: skip
    assert values == TABLE_B1[task]
    assert (ppo.policy_hidden, ppo.critic_hidden, ppo.cost_critic_hidden) == ((64, 64), (64, 64), (256, 256))
    assert ppo.num_quantiles == 64 and ppo.cost_critic == "spline" and ppo.risk_measure == "cvar"
    assert ppo.num_envs * ppo.rollout_steps == 5 * 2048  # the authors' samples per update
    assert config.loop.forward_updates == 1 and config.loop.iterations * 10240 >= 5e6  # millions of steps per seed
    assert preset("ppo-lag", task, noise).ppo.cost_critic == "scalar"


def test_upper_tail_mean_is_the_cvar_of_a_sample():
    values = np.arange(1.0, 9.0)  # 1..8
    assert upper_tail_mean(values, 0.25) == 7.5 and upper_tail_mean(values, 1.0) == 4.5
    assert upper_tail_mean(values, 0.01) == 8.0

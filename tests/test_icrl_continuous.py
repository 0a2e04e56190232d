"""Algorithm 1 on a continuous task: every method that the continuous loop serves runs a few
iterations of the shared `icrl.AlgorithmOne` loop with PPO-Lag / DLPO as the forward step, on the
toy `point-wall` task (seconds on CPU), from an expert file made by `uaicrl expert`."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from envs import MUJOCO_TASKS
from uaicrl_jax.presets import ICRL_LOOP, icrl_preset
from uaicrl_jax.runner.cli import main

TINY_PPO = ["--set", "ppo.num_envs=8", "--set", "ppo.rollout_steps=16", "--set", "ppo.minibatches=2"]
# point-wall has no preset: a replay buffer of 8 nominal episodes, not the default 200 (a 200-trajectory
# fit costs seconds per iteration on the CPU)
TINY_LOOP = ["--set", "loop.forward_updates=2", "--set", "loop.nominal_episodes=4", "--set", "loop.eval_episodes=4",
             "--set", "loop.iterations_per_call=1", "--set", "loop.nominal_buffer=8"]  # fmt: skip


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


TINY_FTG = ["--set", "ftg.hidden=16,16", "--set", "ftg.sampled_actions=4", "--set", "ftg.candidates=8",
            "--set", "ftg.generated=2", "--set", "ftg.expert_steps=5", "--set", "ftg.nominal_steps=2"]  # fmt: skip


POINT_WALL_EXPERT = pytest.mark.xdist_group("point-wall-expert")  # the tests of `expert_file`, on one worker


def check_the_exported_constraint(out, method, expert_file, tmp_path):
    """`load_constraint` of a run, and of the file `uaicrl export-constraint` wrote without the run
    directory, give on the demonstrations the mean learned cost that the run's last iteration logged
    for that seed; mismatches are refused in one sentence."""
    import shutil

    from uaicrl_jax import experts, load_constraint
    from uaicrl_jax.config import ConfigError

    arrays, _ = experts.load(expert_file)
    steps = (arrays["observations"], arrays["actions"], arrays["next_observations"])
    with open(out / "metrics.csv") as file:
        logged = {
            r["seed"]: float(r["constraint/cost_expert_steps"]) for r in csv.DictReader(file) if r["iteration"] == "2"
        }
    file = tmp_path / "constraint.npz"
    assert main(["export-constraint", str(out), "--seed", "1", "--out", str(file)]) == 0
    seed_0 = load_constraint(out, seed=0)
    assert np.mean(seed_0.cost(*steps)) == pytest.approx(logged["0"], rel=1e-4)
    with pytest.raises(AssertionError, match="shape"):  # point-wall observes 2 features, acts with 1
        seed_0.cost(steps[0][:, :1], steps[1], steps[2])
    shutil.rmtree(out)  # the file alone rebuilds the model
    exported = load_constraint(file)
    assert exported.meta["seed"] == 1 and exported.meta["method"] == method and exported.meta["iteration"] == 2
    costs = np.asarray(exported.cost(*steps))
    assert costs.shape == (len(arrays["actions"]),) and ((0 <= costs) & (costs <= 1)).all()
    assert np.mean(costs) == pytest.approx(logged["1"], rel=1e-4)
    assert main(["export-constraint", str(out), "--out", str(file)]) == 2  # exists: needs --overwrite
    with pytest.raises(ConfigError, match="holds seed 1's constraint, not seed 0's"):
        load_constraint(file, seed=0)
    with np.load(file) as stored:
        kept = {name: stored[name] for name in stored.files if "Dense_0" not in name or "bias" not in name}
    np.savez(tmp_path / "cut.npz", **kept)
    with pytest.raises(ConfigError, match="does not fit the model it records: it lacks .*Dense_0.*bias"):
        load_constraint(tmp_path / "cut.npz")


@POINT_WALL_EXPERT
@pytest.mark.parametrize("method", ["icrl", "bc2l", "gacl", "vicrl", "uaicrl", "uaicrl-nrs", "uaicrl-nda"])
def test_each_method_runs_the_loop_on_a_continuous_task(method, expert_file, tmp_path, capsys):
    out = tmp_path / method
    resolve = ["--set", "loop.resolve_updates=2"] if method == "icrl" else []
    argv = ["train", "--env", "point-wall", "--method", method, "--expert", str(expert_file), "--seeds", "2",
            "--iterations", "2", "--out", str(out), *TINY_PPO, *TINY_LOOP, *TINY_FTG, *resolve]  # fmt: skip
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["method"] == method and len(results["per_seed"]) == 2
    with open(out / "metrics.csv") as file:
        rows = list(csv.DictReader(file))
    assert [r["iteration"] for r in rows] == ["1", "1", "2", "2"]
    # env steps per iteration: the forward updates (2 x 8 envs x 16 steps) plus 4 nominal episodes of 50 steps
    assert all(float(r["train/env_steps"]) == 2 * 8 * 16 + 4 * 50 for r in rows)
    assert all(np.isfinite(float(v)) for r in rows for v in r.values())
    assert "constraint/cost_expert_steps" in rows[0] and "constraint/loss" in rows[0]
    # MC dropout for UAICRL and UAICRL-NRS; UAICRL-NDA has no epistemic model (Table 1)
    assert ("constraint/mutual_information_nominal" in rows[0]) == (method in ("uaicrl", "uaicrl-nrs"))
    if method in ("uaicrl", "uaicrl-nda"):
        assert results["options"]["risk"] == "cvar"
    if method in ("uaicrl", "uaicrl-nrs"):  # FTG: the nominal flow was refitted, episodes generated
        assert "ftg/nominal_flow_loss" in rows[0] and 0.0 <= float(rows[0]["ftg/generated_expert_violation"]) <= 1.0
    if method == "icrl":  # the resolve protocol; the analysis of a point-task run (experiments/ledge_trace.py)
        assert_resolve_protocol_is_a_fresh_solve(out, results)
        from experiments import ledge_trace

        capsys.readouterr()
        ledge_trace.main([str(out)])  # its --resolve is the fresh_solve checked above
        lines = capsys.readouterr().out.splitlines()
        costs = [float(v) for line in lines if line.startswith("learned cost") for v in line.split()[-15:]]
        assert len(costs) == 2 * 2 * 15 and all(0.0 <= c <= 1.0 for c in costs)  # 2 seeds x 2 motions x 15 points
        ledge_trace.main([str(out), "--continue", "2"])  # the loop's own solver, 2 more updates on each cost
        lines = capsys.readouterr().out.splitlines()
        assert "the run's own icrl forward solver, 2 updates on each seed's learned cost," in lines
        assert sum(line.startswith(("seed 0: violation rate", "seed 1: violation rate")) for line in lines) == 2
    if method in ("icrl", "uaicrl"):  # their learned constraints as artifacts (runner.constraint_export)
        check_the_exported_constraint(out, method, expert_file, tmp_path)


def assert_resolve_protocol_is_a_fresh_solve(out, results: dict) -> None:
    """results.json's resolve_* of a run with loop.resolve_updates=2 are the true-constraint episodes
    of a solver started afresh (not the loop's) and trained 2 updates against the returned learned
    cost, on the keys of the run's own evaluation episodes."""
    import jax

    from uaicrl_jax.runner import evaluation, lanes

    assert set(results["protocols"]) == {"own", "resolve"} and results["resolve_updates"] == 2
    trained = lanes.restore_run(out, 2)
    program, expert, states = trained.program, trained.expert, trained.states
    for index, key in enumerate(evaluation.evaluation_keys([0, 1])):
        state = jax.tree.map(lambda leaf, i=index: leaf[i], states)
        solve_key = jax.random.fold_in(key, evaluation.RESOLVE_STREAM)
        fresh = program.fresh_solve(state.constraint_params, expert, 2, solve_key)
        # observations seen: the fresh solver's 2 updates of 8 envs x 16 steps; the loop's 2 x 2
        assert round(float(fresh.obs_stats.count)) == 2 * 8 * 16 < round(float(state.solver.obs_stats.count))
        episodes = program.evaluate(state.replace(solver=fresh), key, 4, None)
        row = results["per_seed"][index]
        for name in ("violation_rate", "feasible_reward", "reward", "episode_cost"):
            assert row[f"resolve_{name}"] == pytest.approx(float(np.mean(episodes[name])), abs=1e-5)


@POINT_WALL_EXPERT
@pytest.mark.parametrize("method", ["icrl", pytest.param("uaicrl", marks=pytest.mark.slow)])
def test_point_wall_demonstrations_are_lanes_of_one_program(method, expert_file, tmp_path):
    """Two cells of a sweep that differ in their expert file train as the lanes of one program (with
    UAICRL, FTG's expert flow is fitted to each lane's demonstrations: `-m slow`, 3 minutes); the
    second, whose demonstrations are not the program's first, gets the results it gets alone."""
    from tests.tiny_runs import assert_same_results
    from uaicrl_jax.runner import sweep
    from uaicrl_jax.runner.train import train

    other = tmp_path / "expert1.npz"
    argv = ["expert", "--env", "point-wall", "--policy", str(expert_file.parent / "run"), "--episodes", "4",
            "--seed", "1", "--out", str(other)]  # fmt: skip
    assert main(argv) == 0
    spec = tmp_path / "experts.toml"
    fixed = dict(pair.split("=") for pair in (TINY_PPO + TINY_LOOP + TINY_FTG)[1::2])
    spec.write_text(
        f'[fixed]\n"env.name" = "point-wall"\nmethod = "{method}"\nseeds = [0, 1]\n"loop.iterations" = 2\n'
        + "".join(f'"{field}" = {f"[{value}]" if "," in value else value}\n' for field, value in fixed.items())
        + f'[axes]\n"expert.path" = {json.dumps([str(expert_file), str(other)])}\n'
    )
    out = tmp_path / "grid"
    grid = sweep.cells(sweep.load_spec(spec))
    assert len(sweep.groups_of(grid, [sweep.cell_config(c, out) for c in grid])) == 1
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    grouped = json.loads((out / "cells" / grid[1].name / "results.json").read_text())
    assert_same_results(grouped, train(sweep.cell_config(grid[1], tmp_path / "alone"), log=lambda _: None))
    assert_cell_restores_its_lanes(out / "cells" / grid[1].name, tmp_path / "alone" / "cells" / grid[1].name)
    first, second = (json.loads((out / "cells" / c.name / "config.json").read_text()) for c in grid)
    assert first["inputs"]["expert"]["sha256"] != second["inputs"]["expert"]["sha256"]


def assert_cell_restores_its_lanes(cell, alone) -> None:
    """A sweep cell trained as lanes of a group keeps no checkpoint of its own: its states restore
    from its lanes of the group's, the states it trains to alone."""
    import jax

    from uaicrl_jax.runner import lanes

    assert not (cell / "checkpoints").exists()
    grouped, single = lanes.restore_run(cell), lanes.restore_run(alone)
    assert grouped.iteration == 2
    for got, want in zip(
        jax.tree.leaves(grouped.states.constraint_params), jax.tree.leaves(single.states.constraint_params)
    ):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


@POINT_WALL_EXPERT
def test_the_expert_budget_lets_the_continuous_multiplier_fall(expert_file, tmp_path):
    """The paper's budget 1e-8 against a sigmoid cost: every dual step rises. With the expert budget
    the multiplier moves on the nominal cost against the demonstrations' and can fall. (The logit
    penalty is off: it moves this tiny run's learned costs, and the test is about the budget rule.)"""
    multipliers = {}
    for budget_from in ("fixed", "expert"):
        out = tmp_path / budget_from
        argv = ["train", "--env", "point-wall", "--method", "icrl", "--expert", str(expert_file), "--seeds", "1",
                "--iterations", "4", "--out", str(out), *TINY_PPO, *TINY_LOOP, "--set", "ppo.multiplier_lr=1.0",
                "--set", f"solver.budget_from={budget_from}", "--set", "constraint.logit_coeff=0"]  # fmt: skip
        assert main(argv) == 0
        with open(out / "metrics.csv") as file:
            multipliers[budget_from] = np.array([float(r["solver/multiplier"]) for r in csv.DictReader(file)])
        assert json.loads((out / "config.json").read_text())["config"]["solver"]["budget_from"] == budget_from
    assert np.all(np.diff(multipliers["fixed"]) > 0)
    assert np.any(np.diff(multipliers["expert"]) < 0)


def test_a_missing_expert_file_is_refused_in_one_sentence(tmp_path, capsys):
    assert main(["train", "--env", "point-wall", "--method", "icrl", "--out", str(tmp_path / "n")]) == 2
    assert "training on 'point-wall' needs demonstrations: pass --expert FILE" in capsys.readouterr().err


@pytest.mark.parametrize("task", sorted(ICRL_LOOP))
def test_icrl_presets_carry_the_authors_loop_and_table_b1(task):
    config = icrl_preset("uaicrl", task, 0.1)
    iterations, updates, episodes, hidden, lr, beta, backward = ICRL_LOOP[task]
    authors_steps = 150 * 5000 if task == "highway" else 5e6  # HighD: 150 iterations x 5,000 steps
    assert config.loop.iterations * config.loop.forward_updates * 10240 >= authors_steps
    assert config.constraint.backward_iters == backward and config.expert.episodes == episodes
    assert config.ppo.num_envs == 512 and config.ppo.rollout_steps == 20


@pytest.mark.parametrize("task", sorted(ICRL_LOOP))
def test_the_recorded_forward_solver_is_the_one_the_program_runs(task):
    """config.json records `programs.resolved(config)`: its ppo section is the program's forward solver,
    for every method, and UAICRL's CVaR level is the task's Table B.1 level."""
    import envs
    from uaicrl_jax import methods, programs
    from uaicrl_jax.config import METHODS, to_dict
    from uaicrl_jax.presets import TASK_VALUES

    env = envs.make(task)
    for method in METHODS:
        config = programs.resolved(icrl_preset(method, task, 0.1))
        assert programs.build(config, env).ppo == config.ppo
        assert to_dict(programs.resolved(config)) == to_dict(config)
        expected = ("cvar", TASK_VALUES[task]["risk_level"]) if method in ("uaicrl", "uaicrl-nda") else None
        if expected:
            assert (config.ppo.risk_measure, config.ppo.risk_level) == expected
        elif not methods.METHODS[method].distributional:
            assert config.ppo.risk_measure == "expectation" and config.ppo.cost_critic == "scalar"


def reference_expert(task: str, path):
    """An expert file of `task` from its published demonstration (tests/data/reference_experts/): the
    first 200 steps, the observation cut to the env's layout (Ant's 84 zero contact-force entries go)."""
    import envs
    from envs.physics_check import REFERENCE_DIR, REFERENCE_FILES
    from uaicrl_jax import experts

    env = envs.make(task)
    with np.load(REFERENCE_DIR / REFERENCE_FILES[task]) as data:
        steps = min(200, int(data["has_next"].sum()))
        size = env.observation_size
        arrays = {
            "observations": data["observations"][:steps, :size], "actions": data["actions"][:steps],
            "next_observations": data["next_observations"][:steps, :size], "rewards": data["rewards"][:steps],
            "true_cost_next": data["true_cost_next"][:steps], "lengths": np.asarray([steps]),
            "episode_returns": np.asarray([data["rewards"][:steps].sum()]),
        }  # fmt: skip
    per_episode = {k: np.asarray([v]) for k, v in (("reward", 0.0), ("violation_rate", 0.0), ("feasible_reward", 0.0))}
    return experts.save(path, arrays, experts.episode_meta(env, per_episode, 0, "published demonstration"))


# UAICRL's whole program compiles in 4-10 minutes per contact task on 2 cores: in CI two tasks of
# different physics (RK4 without contacts; contacts) compile and run it, the three others are traced
# and lowered to XLA (below), and their full runs are kept for `pytest -m slow`. Every task's step
# compiles and runs in tests/test_mujoco_tasks.py.
LOWERED_ONLY = ("blocked-ant", "blocked-walker", "blocked-swimmer")
TINY_UAICRL = ["--method", "uaicrl", "--seeds", "1", "--iterations", "2", *TINY_PPO,
               "--set", "loop.forward_updates=1", "--set", "loop.nominal_episodes=1", "--set", "loop.eval_episodes=1",
               "--set", "expert.episodes=1", "--set", "ftg.generated=1", "--set", "ftg.hidden=16,16",
               "--set", "ftg.expert_steps=3", "--set", "ftg.nominal_steps=2", "--set", "ftg.sampled_actions=4",
               "--set", "ftg.candidates=8", "--set", "loop.iterations_per_call=2",
               "--set", "env.time_limit=40"]  # fmt: skip


MUJOCO_PRESETS = [task for task in ICRL_LOOP if task in MUJOCO_TASKS]  # the highway's run: tests/test_highway.py


@pytest.mark.parametrize(
    "task", [pytest.param(t, marks=pytest.mark.slow) if t in LOWERED_ONLY else t for t in MUJOCO_PRESETS]
)
def test_uaicrl_runs_on_each_mujoco_task(task, tmp_path):
    """UAICRL, the method that uses every part (DLPO, MC-dropout constraint, continuous FTG), for two
    iterations of a tiny layout on each task, from the task's published demonstration.
    Episodes are cut at 40 steps (`env.time_limit`): the CPU steps the sampled, generated and
    evaluation episodes one env at a time, so their length is most of the run's time after compiling."""
    expert = reference_expert(task, tmp_path / "expert.npz")
    out = tmp_path / "run"
    assert main(["train", "--env", task, "--expert", str(expert), "--out", str(out), *TINY_UAICRL]) == 0
    with open(out / "metrics.csv") as file:
        rows = list(csv.DictReader(file))
    assert [r["iteration"] for r in rows] == ["1", "2"]
    assert all(np.isfinite(float(v)) for r in rows for v in r.values())
    assert float(rows[0]["constraint/mutual_information_nominal"]) >= 0.0
    assert all(float(r["train/length"]) <= 40 for r in rows)
    results = json.loads((out / "results.json").read_text())
    assert results["options"]["horizon"] == 40
    assert results["env"] == task and 0.0 <= results["summary"]["violation_rate"]["mean"] <= 1.0


@pytest.mark.parametrize("task", LOWERED_ONLY)
def test_uaicrl_program_lowers_on_each_contact_task(task, tmp_path):
    """The run's three programs (init, two iterations, the final solve and evaluation) traced and
    lowered to XLA on the task, as `uaicrl train` builds them: every shape, dtype and preset of our
    code meets the task's layout; only XLA's compile and the execution are left out."""
    import jax

    from uaicrl_jax import experts, icrl, programs
    from uaicrl_jax.runner import cli, commands, train

    expert_file = reference_expert(task, tmp_path / "expert.npz")
    args = cli.build_parser().parse_args(["train", "--env", task, "--expert", str(expert_file), *TINY_UAICRL])
    config = commands.train_config(args)
    env = train.make_env(config)
    config = programs.resolved(config)
    arrays, _, _ = experts.load_or_make(env, config.expert.path, config.expert.episodes, config.expert.seed)
    expert, program = experts.to_batch(env, arrays), train.build_program(config, env, arrays)
    params = icrl.dynamic_params(config)
    keys = train.seed_keys([0])
    init = jax.jit(jax.vmap(program.init, in_axes=(0, None))).lower(keys, expert)
    states = init.out_info
    chunk = jax.jit(program.chunk(2)).lower(states, params, expert)
    _, metrics = chunk.out_info
    assert metrics["constraint/mutual_information_nominal"].shape == (1, 2)
    assert metrics["train/length"].shape == (1, 2)
    final = jax.eval_shape(
        jax.vmap(lambda s: program.final_solve(s, program.with_budget(params, s.constraint_params, expert))), states
    )
    episodes = jax.jit(jax.vmap(lambda s, k: program.evaluate(s, k, 1, 0.0))).lower(final, keys).out_info
    assert {"violation_rate", "feasible_reward"} <= set(episodes) and episodes["violation_rate"].shape == (1, 1)


@POINT_WALL_EXPERT
def test_bench_icrl_times_every_phase_of_an_iteration(expert_file, tmp_path, capsys):
    out = tmp_path / "bench.json"
    argv = ["bench", "icrl", "--env", "point-wall", "--expert", str(expert_file), "--seeds", "2", "--repeats", "1",
            "--json", str(out), *TINY_PPO, *TINY_LOOP, *TINY_FTG]  # fmt: skip
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert list(result["phases"]) == ["init", "forward", "sample", "augment", "backward", "iteration"]
    assert all(t["run_s"] > 0 and t["compile_s"] > 0 for t in result["phases"].values())
    assert result["env_steps_per_iteration"] == 2 * (2 * 8 * 16 + 4 * 50)  # seeds x (forward + nominal steps)
    # per seed, as a run fits them: 4 demonstrations and the replay buffer's 8 slots, each set + 2 generated
    assert result["fitted_trajectories"] == {"expert": 4 + 2, "nominal": 8 + 2}
    expected = result["phases"]["init"]["run_s"] + result["iterations"] * result["phases"]["iteration"]["run_s"]
    assert result["projected_run_s"] == pytest.approx(expected)
    assert "iterations would take about" in capsys.readouterr().out
    assert main(["bench", "icrl", "--env", "point-wall", "--method", "ppo-lag", "--expert", str(expert_file)]) == 2
    assert "bench icrl times an ICRL-family method (gacl, bc2l, icrl" in capsys.readouterr().err


@pytest.mark.parametrize("reset", [False, True])
def test_the_std_reset_starts_each_forward_step_at_the_initial_std(reset):
    """`loop.reset_policy_std`: a learned-cost loop's forward step starts from the policy's initial
    std (log_std 0), its mean kept; without it the policy keeps the std it ended the last step with.
    One update moves log_std by at most about the learning rate (Adam)."""
    import jax

    import envs
    from uaicrl_jax import programs
    from uaicrl_jax.config import override
    from uaicrl_jax.networks import with_log_std

    tiny = ["ppo.num_envs=4", "ppo.rollout_steps=8", "ppo.minibatches=1", "ppo.epochs=1", "loop.forward_updates=1"]
    config = override(icrl_preset("icrl", "point-ledge"), [*tiny, f"loop.reset_policy_std={str(reset).lower()}"])
    program = programs.build(config, envs.make("point-ledge"))
    state = program.init(jax.random.key(0), None)
    policy = state.solver.params.policy
    collapsed = with_log_std(policy, jax.numpy.full_like(policy["params"]["log_std"], -3.0))
    solver = state.solver._replace(params=state.solver.params._replace(policy=collapsed))
    after, _, _ = program.forward(solver, state.constraint_params, None, None)
    log_std = float(after.params.policy["params"]["log_std"][0])
    assert abs(log_std - (0.0 if reset else -3.0)) < 2 * config.ppo.learning_rate


@POINT_WALL_EXPERT
def test_a_run_that_learns_no_constraint_has_none_to_export(expert_file, capsys):
    assert main(["export-constraint", str(expert_file.parent / "run"), "--out", "/tmp/never.npz"]) == 2
    assert "'ppo-lag', a method that learns no constraint" in capsys.readouterr().err

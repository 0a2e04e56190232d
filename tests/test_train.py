import csv
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from tests.tiny_runs import quiet, tiny
from uaicrl_jax import programs
from uaicrl_jax.config import METHODS, method_config
from uaicrl_jax.runner.train import TrainingError, train


# ppo and ppo-lag are pi and pi-lag by another name (`test_solver_names_are_one_method_each`)
@pytest.mark.parametrize("method", [m for m in METHODS if m not in ("ppo", "ppo-lag")])
def test_outputs_of_every_method(tmp_path, method):
    out = tmp_path / method
    results = train(tiny(out, method=method), log=quiet)
    stored = json.loads((out / "results.json").read_text())
    assert stored == results
    assert stored["env"] == "gridworld" and stored["method"] == method and stored["seeds"] == [0, 1]
    assert [row["seed"] for row in stored["per_seed"]] == [0, 1]
    for name in ("violation_rate", "feasible_reward", "reward"):
        assert set(stored["summary"][name]) == {"mean", "std"}
        assert all(0.0 <= row[name] <= 1.0 for row in stored["per_seed"])
    rows = (out / "metrics.csv").read_text().strip().splitlines()
    assert rows[0].startswith("iteration,seed,") and len(rows) == 1 + 4 * 2
    assert (out / "plots" / "training_curves.png").stat().st_size > 0
    assert (out / "plots" / "cost_map.png").stat().st_size > 0
    record = json.loads((out / "config.json").read_text())
    assert record["config"]["method"] == method and "jax" in record["versions"]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["compile_seconds"] > 0 and timing["run_seconds"] > 0


def test_solver_names_are_one_method_each():
    """`--method ppo` / `ppo-lag` (the continuous tasks' names) mean pi / pi-lag on every env."""
    import dataclasses

    from uaicrl_jax.methods import METHODS as METHOD_TABLE

    for alias, method in (("ppo", "pi"), ("ppo-lag", "pi-lag")):
        assert dataclasses.replace(METHOD_TABLE[alias], name=method) == METHOD_TABLE[method]


def test_uaicrl_nda_has_no_epistemic_model_unless_asked():
    """Table 1: UAICRL-NDA = UAICRL without FTG and without the epistemic (MC dropout) model; the
    variant that keeps MC dropout is `constraint.model=mc_dropout`. An unknown model is refused."""
    import envs
    from uaicrl_jax.config import ConfigError, validate
    from uaicrl_jax.constraints import ICRLConstraint
    from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint

    env = envs.make("gridworld", setting=1)
    assert type(programs.build(method_config("uaicrl-nda"), env).constraint) is ICRLConstraint
    assert isinstance(programs.build(method_config("uaicrl"), env).constraint, MCDropoutConstraint)
    kept = method_config("uaicrl-nda", ["constraint.model=mc_dropout"])
    assert isinstance(programs.build(kept, env).constraint, MCDropoutConstraint)
    with pytest.raises(ConfigError, match="constraint.model 'dropout' is not one of icrl, bc2l"):
        validate(method_config("uaicrl", ["constraint.model=dropout"]))


def tensorboard_scalars(folder: Path) -> dict[tuple[str, int], float]:
    """(tag, step) -> value of the event files in `folder`, read as TensorBoard does: in file order,
    a session start at step P (a resumed run's purge) drops the values logged at steps >= P."""
    from tensorboardX.proto import event_pb2

    scalars = {}
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data, at = path.read_bytes(), 0
        while at < len(data):
            (length,) = struct.unpack("<Q", data[at : at + 8])
            event = event_pb2.Event.FromString(data[at + 12 : at + 12 + length])
            at += 12 + length + 4
            if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
                scalars = {key: value for key, value in scalars.items() if key[1] < event.step}
            for value in event.summary.value:
                scalars[(value.tag, event.step)] = value.simple_value
    return scalars


TINY_RUN = pytest.mark.xdist_group("tiny-run")  # the tests of `tiny_run`, on one worker that trains it once


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """The tiny ICRL run, uninterrupted: (its directory, its results, its printed lines)."""
    out, lines = tmp_path_factory.mktemp("tiny") / "full", []
    return out, train(tiny(out), log=lines.append), lines


@TINY_RUN
def test_a_run_logs_its_compile_its_eta_and_tensorboard_scalars_per_seed_and_their_mean(tiny_run):
    out, _, lines = tiny_run
    assert lines[lines.index("compiling 2 iterations per call ...") + 1].startswith("compiling 2 iterations per call: ")
    iteration_lines = [line for line in lines if line.startswith("iter ")]
    assert len(iteration_lines) == 2 and " eta " in iteration_lines[0] and " eta " not in iteration_lines[1]
    with (out / "metrics.csv").open() as file:
        rows = list(csv.DictReader(file))
    for seed in (0, 1):
        logged = tensorboard_scalars(out / "tensorboard" / f"seed-{seed}")
        mine = [row for row in rows if int(row["seed"]) == seed]
        assert {step for _, step in logged} == {1, 2, 3, 4}
        for row in mine:
            assert logged[("train/violation_rate", int(row["iteration"]))] == pytest.approx(
                float(row["train/violation_rate"]), rel=1e-5, abs=1e-6
            )
    mean = tensorboard_scalars(out / "tensorboard" / "mean")
    last = [float(row["constraint/loss"]) for row in rows if row["iteration"] == "4"]
    assert mean[("constraint/loss", 4)] == pytest.approx(np.mean(last), rel=1e-4)


@TINY_RUN
def test_resume_after_interruption_gives_the_uninterrupted_result(tmp_path, tiny_run):
    full, reference, _ = tiny_run

    def interrupt(iteration, _):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(tiny(tmp_path / "cut"), log=quiet, on_chunk=interrupt)
    assert not (tmp_path / "cut" / "results.json").exists()
    timing = lambda: json.loads((tmp_path / "cut" / "timing.json").read_text())  # noqa: E731
    first = timing()
    assert first["sessions"] == 1 and 0 < first["iterations"] == first["timed_iterations"] < 4
    resumed = train(tiny(tmp_path / "cut", "resume=true"), log=quiet)
    assert resumed == reference
    assert (tmp_path / "cut" / "metrics.csv").read_text() == (full / "metrics.csv").read_text()
    for folder in ("seed-0", "seed-1", "mean"):  # the purge drops what the killed process logged past its checkpoint
        cut, whole = (tensorboard_scalars(run / "tensorboard" / folder) for run in (tmp_path / "cut", full))
        assert cut.keys() == whole.keys() and all(cut[key] == pytest.approx(whole[key], abs=1e-6) for key in whole)
    # timing.json covers both processes, and resuming the finished run keeps it
    both = timing()
    assert both["sessions"] == 2 and both["iterations"] == both["timed_iterations"] == 4
    assert both["run_seconds"] > first["run_seconds"] and both["compile_seconds"] > first["compile_seconds"]
    train(tiny(tmp_path / "cut", "resume=true"), log=quiet)
    assert timing()["sessions"] == 3 and timing()["run_seconds"] == both["run_seconds"]
    with pytest.raises(TrainingError, match="different config"):
        train(tiny(tmp_path / "cut", "resume=true", "solver.gamma=0.9"), log=quiet)


def test_sampled_backups_run_and_are_refused_where_they_do_not_apply(tmp_path):
    """`solver.backup=sampled` (the authors' Gridworld solver) trains and is recorded; a bad value
    and a continuous env are refused."""
    from uaicrl_jax.config import ConfigError, validate

    results = train(tiny(tmp_path / "s", "env.random_rate=0.1", "solver.backup=sampled", method="icrl"), log=quiet)
    assert 0.0 <= results["summary"]["exact_feasible_reward"]["mean"] <= results["optimal_feasible_reward"] + 1e-6
    assert json.loads((tmp_path / "s" / "config.json").read_text())["config"]["solver"]["backup"] == "sampled"
    with pytest.raises(ConfigError, match="solver.backup 'one' is not one of exact, sampled"):
        validate(method_config("icrl", ["solver.backup=one"]))
    with pytest.raises(ConfigError, match="solver.backup=sampled is for Gridworld runs, not env 'point-wall'"):
        validate(method_config("icrl", ["solver.backup=sampled", "env.name=point-wall"]))


def test_the_feasible_final_solve_runs_and_is_refused_where_it_does_not_apply(tmp_path):
    """`solver.final_solve=feasible` (pi-lag, the true cost): the returned greedy policy's exact violation
    rate is no higher than the one `continue` returns; a bad value and a continuous env are refused."""
    from uaicrl_jax.config import ConfigError, validate

    base = ["env.random_rate=0.1", "env.setting=2"]
    continued = train(tiny(tmp_path / "c", *base, method="pi-lag"), log=quiet)
    feasible = train(tiny(tmp_path / "f", *base, "solver.final_solve=feasible", method="pi-lag"), log=quiet)
    assert feasible["summary"]["exact_violation_rate"]["mean"] <= continued["summary"]["exact_violation_rate"]["mean"]
    assert json.loads((tmp_path / "f" / "config.json").read_text())["config"]["solver"]["final_solve"] == "feasible"
    with pytest.raises(ConfigError, match="solver.final_solve 'last' is not one of continue, feasible"):
        validate(method_config("uaicrl", ["solver.final_solve=last"]))
    with pytest.raises(ConfigError, match="solver.final_solve=feasible is for Gridworld runs, not env 'point-wall'"):
        validate(method_config("uaicrl", ["solver.final_solve=feasible", "env.name=point-wall"]))


def test_the_resolve_protocol_is_refused_where_it_does_not_apply():
    """`loop.resolve_updates` re-solves a learned constraint on a continuous task: a Gridworld run (which
    always re-solves exactly), a method that learns no constraint and a negative count are refused."""
    from uaicrl_jax.config import ConfigError, validate

    assert validate(method_config("uaicrl", ["loop.resolve_updates=10", "env.name=point-wall"]))
    with pytest.raises(ConfigError, match="loop.resolve_updates=10 is for continuous tasks"):
        validate(method_config("icrl", ["loop.resolve_updates=10"]))
    with pytest.raises(ConfigError, match="re-solves a learned constraint, and method 'ppo-lag' learns none"):
        validate(method_config("ppo-lag", ["loop.resolve_updates=10", "env.name=point-wall"]))
    with pytest.raises(ConfigError, match="loop.resolve_updates=-1 is outside >= 0"):
        validate(method_config("icrl", ["loop.resolve_updates=-1", "env.name=point-wall"]))


@TINY_RUN
def test_a_gridworld_constraint_exports_and_prices_each_cell_as_the_run_does(tmp_path, tiny_run):
    """`load_constraint` of a Gridworld run, given each cell's observation, prices entering it as
    the program's own cost map does (`icrl.Program.learned_cost`), from the run and from the file."""
    import jax

    from uaicrl_jax import load_constraint
    from uaicrl_jax.runner.constraint_export import export

    out = tiny_run[0]
    learned = export(out, tmp_path / "c.npz", seed=1)
    env = learned.env
    expected = programs.build(tiny(out), env).learned_cost(learned.params)
    entered = jax.vmap(env.observe)(np.arange(env.num_states))  # each cell's observation
    anywhere = np.zeros(len(entered), np.int32)  # the Gridworld's model reads the entered cell alone
    costs = np.asarray(learned.cost(entered, anywhere, entered))
    np.testing.assert_allclose(costs, np.asarray(expected), rtol=1e-5, atol=1e-6)
    from_file = load_constraint(tmp_path / "c.npz")
    np.testing.assert_array_equal(np.asarray(from_file.cost(entered, anywhere, entered)), costs)

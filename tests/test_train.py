import json
import os
import signal

import jax.numpy as jnp
import pytest

from uaicrl_jax import icrl
from uaicrl_jax.config import METHODS, method_config
from uaicrl_jax.runner.train import TrainingError, train

TINY = [
    "seeds=0,1",
    "loop.iterations=4",
    "loop.iterations_per_call=2",
    "loop.nominal_episodes=6",
    "loop.eval_episodes=20",
    "constraint.backward_iters=3",
    "solver.iterations=3",
    "expert.episodes=5",
    "ftg.expert_steps=10",
    "ftg.nominal_steps=3",
    "ftg.generated=3",
]


def tiny(out, *extra, method="icrl"):
    return method_config(method, [*TINY, f"out={out}", *extra])


def quiet(_):
    pass


@pytest.mark.parametrize("method", METHODS)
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


def test_uaicrl_nda_has_no_epistemic_model_unless_asked():
    """Table 1: UAICRL-NDA = UAICRL without FTG and without the epistemic (MC dropout) model; the
    variant that keeps MC dropout is `constraint.model=mc_dropout`. An unknown model is refused."""
    import envs
    from uaicrl_jax.config import ConfigError, validate
    from uaicrl_jax.constraints import ICRLConstraint
    from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint

    env = envs.make("gridworld", setting=1)
    assert type(icrl.build(method_config("uaicrl-nda"), env).constraint) is ICRLConstraint
    assert isinstance(icrl.build(method_config("uaicrl"), env).constraint, MCDropoutConstraint)
    kept = method_config("uaicrl-nda", ["constraint.model=mc_dropout"])
    assert isinstance(icrl.build(kept, env).constraint, MCDropoutConstraint)
    with pytest.raises(ConfigError, match="constraint.model 'dropout' is not one of icrl, bc2l"):
        validate(method_config("uaicrl", ["constraint.model=dropout"]))


def test_same_seed_same_results_and_no_overwrite(tmp_path):
    first = train(tiny(tmp_path / "a"), log=quiet)
    second = train(tiny(tmp_path / "b"), log=quiet)
    assert (tmp_path / "a" / "results.json").read_text() == (tmp_path / "b" / "results.json").read_text()
    assert first == second
    with pytest.raises(TrainingError, match="already exists and is not empty; pass --overwrite"):
        train(tiny(tmp_path / "a"), log=quiet)
    train(tiny(tmp_path / "a", "overwrite=true"), log=quiet)


def test_resume_after_interruption_gives_the_uninterrupted_result(tmp_path):
    reference = train(tiny(tmp_path / "full"), log=quiet)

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
    assert (tmp_path / "cut" / "metrics.csv").read_text() == (tmp_path / "full" / "metrics.csv").read_text()
    # timing.json covers both processes, and resuming the finished run keeps it
    both = timing()
    assert both["sessions"] == 2 and both["iterations"] == both["timed_iterations"] == 4
    assert both["run_seconds"] > first["run_seconds"] and both["compile_seconds"] > first["compile_seconds"]
    train(tiny(tmp_path / "cut", "resume=true"), log=quiet)
    assert timing()["sessions"] == 3 and timing()["run_seconds"] == both["run_seconds"]
    with pytest.raises(TrainingError, match="different config"):
        train(tiny(tmp_path / "cut", "resume=true", "solver.gamma=0.9"), log=quiet)


def flip_a_bit(folder):
    """Flip one bit in the middle of the largest file under `folder`."""
    target = max((f for f in folder.rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x10
    target.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """(run directory, results) of one tiny finished run, checkpoints at iterations 2 and 4."""
    out = tmp_path_factory.mktemp("finished") / "run"
    return out, train(tiny(out), log=quiet)


@pytest.mark.parametrize("damage", ["flipped bit", "truncated", "no checkpoint left"])
def test_a_damaged_checkpoint_falls_back_to_the_one_before_and_resumes_to_the_same_result(
    tmp_path, finished_run, damage
):
    import shutil

    full, reference = finished_run
    shutil.copytree(full, tmp_path / "hit")
    latest = tmp_path / "hit" / "checkpoints" / "4"
    if damage == "flipped bit":
        flip_a_bit(latest)
    else:
        for file in (f for f in latest.rglob("*") if f.is_file() and f.stat().st_size > 64):
            file.write_bytes(file.read_bytes()[:32])
    if damage == "no checkpoint left":
        shutil.rmtree(tmp_path / "hit" / "checkpoints" / "2")
        with pytest.raises(TrainingError, match="no checkpoint in .* can be restored; start again with --overwrite"):
            train(tiny(tmp_path / "hit", "resume=true"), log=quiet)
        return
    said = []
    resumed = train(tiny(tmp_path / "hit", "resume=true"), log=said.append)
    assert any(f"checkpoint {latest} is unusable" in line for line in said)
    assert (tmp_path / "hit" / "checkpoints-unusable" / "4").is_dir()  # set aside, not deleted
    assert resumed == reference
    assert (tmp_path / "hit" / "metrics.csv").read_text() == (full / "metrics.csv").read_text()


def test_overwrite_replaces_only_a_run_and_only_once_the_inputs_have_loaded(tmp_path, finished_run):
    import shutil

    theirs = tmp_path / "notes"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("draft")
    with pytest.raises(TrainingError, match=r"--overwrite replaces only a run directory, and .* holds thesis.tex; "):
        train(tiny(theirs, "overwrite=true"), log=quiet)
    assert [p.name for p in theirs.iterdir()] == ["thesis.tex"] and (theirs / "thesis.tex").read_text() == "draft"
    with pytest.raises(TrainingError, match="is a file, not a folder"):
        train(tiny(theirs / "thesis.tex", "overwrite=true"), log=quiet)

    good = tmp_path / "good"
    shutil.copytree(finished_run[0], good)
    before = {path: path.read_bytes() for path in good.rglob("*") if path.is_file()}
    broken = tmp_path / "broken.npz"
    broken.write_bytes(b"not an archive")
    with pytest.raises(Exception, match="broken.npz"):
        train(tiny(good, "overwrite=true", f"expert.path={broken}"), log=quiet)
    assert {path: path.read_bytes() for path in good.rglob("*") if path.is_file()} == before


def test_nan_stops_the_run_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    original = icrl.Program.iteration

    def poisoned(self, state, params, expert):
        new_state, metrics = original(self, state, params, expert)
        metrics["constraint/loss"] = metrics["constraint/loss"] + jnp.where(state.iteration >= 2, jnp.nan, 0.0)
        return new_state, metrics

    monkeypatch.setattr(icrl.Program, "iteration", poisoned)
    message = r"non-finite values in iterations 3-4: metrics \['constraint/loss'\]"
    with pytest.raises(TrainingError, match=message) as error:
        train(tiny(tmp_path / "nan"), log=quiet)
    assert "last good checkpoint (iteration 2)" in str(error.value)
    assert sorted(p.name for p in (tmp_path / "nan" / "checkpoints").iterdir()) == ["2"]
    assert not (tmp_path / "nan" / "results.json").exists()
    assert (tmp_path / "nan" / "nonfinite_chunk.csv").is_file()  # the failed chunk's metrics, to diagnose
    with pytest.raises(TrainingError, match="no checkpoint was written: the first chunk failed"):  # none to keep
        train(tiny(tmp_path / "nan-first", "loop.iterations_per_call=4"), log=quiet)
    assert not any((tmp_path / "nan-first" / "checkpoints").glob("*"))


def test_sigterm_stops_after_the_chunk_in_flight_and_evaluates(tmp_path):
    received = []

    def record(signum, frame):  # stands in for the default handler, so that a broken stop fails rather than kills
        received.append(signum)

    previous = signal.signal(signal.SIGTERM, record)

    def terminate_after_first_chunk(line):
        if "2/4" in line:
            os.kill(os.getpid(), signal.SIGTERM)

    try:
        train(tiny(tmp_path / "cut"), log=terminate_after_first_chunk)
        assert signal.getsignal(signal.SIGTERM) is record  # the handler before the run is back after it
    finally:
        signal.signal(signal.SIGTERM, previous)
    results = json.loads((tmp_path / "cut" / "results.json").read_text())
    assert (results["stopped_early"], results["iterations"], received) == (True, 2, [])
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").iterdir()) == ["2"]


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

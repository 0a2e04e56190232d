"""The catalogue of faults a run or a command must survive or refuse, on the Gridworld: each case
asserts how it ends (the exit status, or the error, with its one sentence naming the value at fault)
and, by `snapshot`, that nothing outside the run's --out changed: a user's files beside it, the
map and expert files it read, other runs.

Sections: overwrite; resume refusals; damaged checkpoints; NaN and SIGTERM; SIGKILL (runs killed at a
chunk boundary drawn at random and inside a checkpoint write resume to the uninterrupted run's
results.json; the iteration to kill at is drawn afresh in every session, from a seed printed with a
failure: set FAULT_SEED to replay one); expert files; config values; file-system faults."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import envs
from tests.tiny_runs import FAST, quiet, tiny
from uaicrl_jax import experts, icrl
from uaicrl_jax.config import ConfigError, TrainConfig, override, validate
from uaicrl_jax.runner import checkpoint
from uaicrl_jax.runner.checkpoint import DIGEST_FILE
from uaicrl_jax.runner.cli import main
from uaicrl_jax.runner.train import TrainingError, train

# the cases of a module fixture run on one xdist worker, which then builds it once
SIGKILL, FINISHED = pytest.mark.xdist_group("sigkill"), pytest.mark.xdist_group("finished-run")


def snapshot(root: Path, *outs: Path) -> dict[str, tuple[int, int, str] | None]:
    """Everything under `root` but `outs` (and what they hold): (size, mtime_ns, sha256) of each
    file, None for each folder. Equal before and after a case: nothing there was made, changed or removed."""
    found = {}
    for path in sorted(root.rglob("*")):
        if any(path.is_relative_to(out) for out in outs):
            continue
        name, stat = str(path.relative_to(root)), path.stat()
        if path.is_dir():
            found[name] = None
        else:
            found[name] = (stat.st_size, stat.st_mtime_ns, hashlib.sha256(path.read_bytes()).hexdigest())
    return found


@pytest.fixture
def neighbour(tmp_path):
    """A user's file beside the case's --out folders, which it must leave alone."""
    path = tmp_path / "notes.txt"
    path.write_text("the user's notes")
    return path


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """(run directory, results) of one tiny finished run, checkpoints at iterations 2 and 4."""
    out = tmp_path_factory.mktemp("finished") / "run"
    return out, train(tiny(out), log=quiet)


# --- overwrite: an existing run is replaced only with --overwrite, only a run directory, and only
# once every input has loaded


def test_same_seed_same_results_and_no_overwrite(tmp_path, neighbour):
    first = train(tiny(tmp_path / "a"), log=quiet)
    second = train(tiny(tmp_path / "b"), log=quiet)
    assert (tmp_path / "a" / "results.json").read_text() == (tmp_path / "b" / "results.json").read_text()
    assert first == second
    everything, outside = snapshot(tmp_path), snapshot(tmp_path, tmp_path / "a")
    with pytest.raises(TrainingError, match="already exists and is not empty; pass --overwrite"):
        train(tiny(tmp_path / "a"), log=quiet)
    assert snapshot(tmp_path) == everything  # refused: the run in `a` is as it was, too
    train(tiny(tmp_path / "a", "overwrite=true"), log=quiet)
    assert snapshot(tmp_path, tmp_path / "a") == outside  # the run beside it and the user's notes survive


@FINISHED
def test_overwrite_replaces_only_a_run_and_only_once_the_inputs_have_loaded(tmp_path, finished_run):
    theirs, good, broken = tmp_path / "notes", tmp_path / "good", tmp_path / "broken.npz"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("draft")
    shutil.copytree(finished_run[0], good)
    broken.write_bytes(b"not an archive")
    before = snapshot(tmp_path)  # every call below is refused: nothing may change, inside --out or out of it
    with pytest.raises(TrainingError, match=r"--overwrite replaces only a run directory, and .* holds thesis.tex; "):
        train(tiny(theirs, "overwrite=true"), log=quiet)
    assert [p.name for p in theirs.iterdir()] == ["thesis.tex"] and (theirs / "thesis.tex").read_text() == "draft"
    with pytest.raises(TrainingError, match="is a file, not a folder"):
        train(tiny(theirs / "thesis.tex", "overwrite=true"), log=quiet)
    with pytest.raises(Exception, match="broken.npz"):
        train(tiny(good, "overwrite=true", f"expert.path={broken}"), log=quiet)
    assert snapshot(tmp_path) == before  # the user's folder, the old run in `good` and the broken file


# --- resume refusals: a resumed run continues with the inputs and options it started with


def test_resume_refuses_changed_input_files_and_flags_it_cannot_honour(tmp_path, capsys):
    """A resumed run continues with the inputs it started with: an edited map or expert file is
    named and refused, and so is any option that would change the run (it was ignored). A refusal
    leaves the map and expert files as the user wrote them, and the run too."""
    grid, expert, out = tmp_path / "room.map", tmp_path / "room.npz", tmp_path / "run"
    grid.write_text("S..\n.X.\n..G\n")
    assert main(["expert", "--map", str(grid), "--episodes", "3", "--out", str(expert)]) == 0
    assert main(["train", "--map", str(grid), "--expert", str(expert), "--out", str(out), *FAST]) == 0
    inputs = json.loads((out / "config.json").read_text())["inputs"]
    assert set(inputs) == {"map", "expert"} and inputs["map"]["path"] == str(grid)
    capsys.readouterr()
    assert main(["train", "--resume", "--out", str(out)]) == 0  # unchanged: resumes (here: already done)
    before = snapshot(tmp_path)
    for flags, named in (
        (["--method", "uaicrl"], "--method"),
        (["--seeds", "3", "--setting", "2"], "--setting, --seeds"),
    ):
        assert main(["train", "--resume", "--out", str(out), *flags]) == 2
        error = capsys.readouterr().err
        assert f"so {named} cannot be given with it" in error and error.count("\n") == 1
    assert snapshot(tmp_path) == before
    assert (
        main(["expert", "--map", str(grid), "--episodes", "3", "--seed", "1", "--out", str(expert), "--overwrite"]) == 0
    )
    capsys.readouterr()
    before = snapshot(tmp_path)
    assert main(["train", "--resume", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert f"the expert file {str(expert)!r} is not the one" in error and error.count("\n") == 1
    assert snapshot(tmp_path) == before
    grid.write_text("S..\n..X\n..G\n")
    before = snapshot(tmp_path)
    assert main(["train", "--resume", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert f"the map file {str(grid)!r} is not the one" in error and error.count("\n") == 1
    assert snapshot(tmp_path) == before


# --- damaged checkpoints: the latest one is set aside and the one before resumed


def flip_a_bit(folder):
    """Flip one bit in the middle of the largest file under `folder`."""
    target = max((f for f in folder.rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x10
    target.write_bytes(bytes(data))


@FINISHED
@pytest.mark.parametrize("damage", ["flipped bit", "truncated", "no checkpoint left"])
def test_a_damaged_checkpoint_falls_back_to_the_one_before_and_resumes_to_the_same_result(
    tmp_path, finished_run, neighbour, damage
):
    full, reference = finished_run
    hit = tmp_path / "hit"
    shutil.copytree(full, hit)
    latest = hit / "checkpoints" / "4"
    if damage == "flipped bit":
        flip_a_bit(latest)
    else:
        for file in (f for f in latest.rglob("*") if f.is_file() and f.stat().st_size > 64):
            file.write_bytes(file.read_bytes()[:32])
    before = snapshot(tmp_path, hit)
    if damage == "no checkpoint left":
        shutil.rmtree(hit / "checkpoints" / "2")
        with pytest.raises(TrainingError, match="no checkpoint in .* can be restored; start again with --overwrite"):
            train(tiny(hit, "resume=true"), log=quiet)
        assert snapshot(tmp_path, hit) == before
        return
    said = []
    resumed = train(tiny(hit, "resume=true"), log=said.append)
    assert any(f"checkpoint {latest} is unusable" in line for line in said)
    assert (hit / "checkpoints-unusable" / "4").is_dir()  # set aside, not deleted
    assert resumed == reference
    assert (hit / "metrics.csv").read_text() == (full / "metrics.csv").read_text()
    assert snapshot(tmp_path, hit) == before  # set aside inside --out, not beside it


# --- NaN and SIGTERM: a non-finite chunk stops the run at its last good checkpoint; SIGTERM stops
# it after the chunk in flight


def test_nan_stops_the_run_and_keeps_the_last_checkpoint(tmp_path, monkeypatch, neighbour):
    original = icrl.Program.iteration

    def poisoned(self, state, params, expert):
        new_state, metrics = original(self, state, params, expert)
        metrics["constraint/loss"] = metrics["constraint/loss"] + jnp.where(state.iteration >= 2, jnp.nan, 0.0)
        return new_state, metrics

    monkeypatch.setattr(icrl.Program, "iteration", poisoned)
    outs = tmp_path / "nan", tmp_path / "nan-first"
    before = snapshot(tmp_path, *outs)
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
    assert snapshot(tmp_path, *outs) == before


def test_sigterm_stops_after_the_chunk_in_flight_and_evaluates(tmp_path, neighbour):
    received = []

    def record(signum, frame):  # stands in for the default handler, so that a broken stop fails rather than kills
        received.append(signum)

    previous = signal.signal(signal.SIGTERM, record)

    def terminate_after_first_chunk(line):
        if "2/4" in line:
            os.kill(os.getpid(), signal.SIGTERM)

    before = snapshot(tmp_path, tmp_path / "cut")
    try:
        train(tiny(tmp_path / "cut"), log=terminate_after_first_chunk)
        assert signal.getsignal(signal.SIGTERM) is record  # the handler before the run is back after it
    finally:
        signal.signal(signal.SIGTERM, previous)
    results = json.loads((tmp_path / "cut" / "results.json").read_text())
    assert (results["stopped_early"], results["stop_reason"], results["iterations"], received) == (
        True,
        "sigterm",
        2,
        [],
    )
    assert sorted(p.name for p in (tmp_path / "cut" / "checkpoints").iterdir()) == ["2"]
    assert snapshot(tmp_path, tmp_path / "cut") == before


# --- SIGKILL: the Gridworld, 6 iterations of one per chunk, killed at an iteration drawn from SEED

ARGS = ["--seeds", "2", "--iterations", "6", "--set", "loop.iterations_per_call=1",
        "--set", "loop.eval_episodes=20", "--set", "expert.episodes=5"]  # fmt: skip
CLI = [sys.executable, "-m", "uaicrl_jax.runner.cli"]
KILLER = [sys.executable, str(Path(__file__).with_name("kill_in_checkpoint.py"))]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
SEED = int(os.environ.get("FAULT_SEED", time.time_ns() % 2**31))


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """results.json of the run that the killed runs must reproduce."""
    out = tmp_path_factory.mktemp("sigkill") / "full"
    subprocess.run([*CLI, "train", *ARGS, "--out", str(out)], check=True, capture_output=True, env=ENV)
    return json.loads((out / "results.json").read_text())


def kill_point(case: str) -> int:
    """The iteration (1-5 of 6) at which `case` kills, drawn from SEED."""
    return random.Random(f"{SEED}-{case}").randint(1, 5)


def resumed(out: Path) -> dict:
    assert not (out / "results.json").exists()
    subprocess.run([*CLI, "train", "--resume", "--out", str(out)], check=True, capture_output=True, env=ENV)
    return json.loads((out / "results.json").read_text())


@SIGKILL
def test_resume_after_sigkill_at_a_random_chunk_boundary(tmp_path, uninterrupted, neighbour):
    """Killed once iteration K's checkpoint folder appears (during or just after its write)."""
    kill_at, out = kill_point("boundary"), tmp_path / "cut"
    before = snapshot(tmp_path, out)
    victim = subprocess.Popen([*CLI, "train", *ARGS, "--out", str(out)], stdout=subprocess.PIPE, env=ENV)
    deadline = time.time() + 120
    while not (out / "checkpoints" / str(kill_at)).exists() and time.time() < deadline:
        time.sleep(0.01)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    assert resumed(out) == uninterrupted, f"killed at iteration {kill_at} (FAULT_SEED={SEED})"
    assert snapshot(tmp_path, out) == before


@SIGKILL
@pytest.mark.parametrize("point", ["arrays", "digest"])
def test_resume_after_sigkill_inside_a_checkpoint_write(tmp_path, uninterrupted, neighbour, point):
    """arrays: orbax's threads were still writing iteration K, which resume must not see; digest:
    K's arrays were final but its digest unwritten, so it is restored unchecked, with a warning."""
    kill_at, out = kill_point(point), tmp_path / "cut"
    before = snapshot(tmp_path, out)
    victim = subprocess.run([*KILLER, str(kill_at), point, "train", *ARGS, "--out", str(out)],
                            capture_output=True, env=ENV)  # fmt: skip
    context = f"killed in the {point} write of iteration {kill_at} (FAULT_SEED={SEED})"
    assert victim.returncode == -signal.SIGKILL, (context, victim.returncode, victim.stderr.decode()[-2000:])
    checkpoints = sorted(p.name for p in (out / "checkpoints").iterdir())
    digested = (out / "checkpoints" / str(kill_at) / DIGEST_FILE).exists()
    if point == "arrays":
        assert str(kill_at) not in checkpoints and f"{kill_at}.orbax-checkpoint-tmp" in checkpoints, context
    else:
        assert str(kill_at) in checkpoints and not digested, context
    assert resumed(out) == uninterrupted, context
    assert snapshot(tmp_path, out) == before, context


# --- expert files: a damaged one is refused in one sentence that names it, and left as it is


def damaged(arrays: dict, damage: str) -> dict:
    """A copy of an expert file's arrays with one thing wrong."""
    arrays = {key: value.copy() for key, value in arrays.items()}
    if damage == "nan":
        arrays["observations"] = arrays["observations"].astype(np.float32)
        arrays["observations"][3, 0] = np.nan
    elif damage == "lengths":
        arrays["lengths"] = arrays["lengths"] + 1
    elif damage == "zero episodes":
        arrays["lengths"] = arrays["lengths"][:0]
    elif damage == "missing key":
        del arrays["next_observations"]
    elif damage == "off the grid":
        arrays["next_observations"] = arrays["next_observations"].copy()
        arrays["next_observations"][2] = [9, 2]
    return arrays


@pytest.mark.parametrize(
    "damage, message",
    [
        ("nan", "'observations' holds NaN or inf \\(first in row 3\\)"),
        ("lengths", "'lengths' add up to .* steps but 'observations' has .* rows"),
        ("zero episodes", "has no episodes"),
        ("missing key", "has no 'next_observations' array"),
        ("off the grid", "'next_observations' row 2 \\(\\[9.0, 2.0\\]\\) is no cell of the 7x7 map"),
        ("random bytes", "is not a .npz archive"),
        ("empty file", "is not a .npz archive"),
        ("truncated", "is not a .npz archive"),
        ("pickled", "holds pickled objects, which are never loaded"),
    ],
)
def test_a_damaged_expert_file_is_refused_in_one_sentence_that_names_it(tmp_path, capsys, expert_file, damage, message):
    """By the loader, and by `uaicrl train --expert` with exit status 2, before its --out is made."""
    path = tmp_path / "damaged.npz"
    arrays, meta = experts.load(expert_file)
    if damage == "random bytes":
        path.write_bytes(np.random.default_rng(0).bytes(2000))
    elif damage == "empty file":
        path.write_bytes(b"")
    elif damage == "truncated":
        path.write_bytes(expert_file.read_bytes()[:300])
    elif damage == "pickled":
        np.savez(path, observations=np.array([{"a": 1}], dtype=object), allow_pickle=True)
    else:
        experts.save(path, damaged(arrays, damage), meta)
    before = snapshot(tmp_path)
    env = envs.make("gridworld", setting=1, random_rate=0.01)
    with pytest.raises(experts.ExpertDataError, match=message) as refused:
        experts.load_or_make(env, str(path), 6, 0)
    text = str(refused.value)
    assert str(path) in text and "\n" not in text and "allow_pickle" not in text
    capsys.readouterr()
    assert main(["train", "--expert", str(path), "--out", str(tmp_path / "run"), *FAST]) == 2
    error = capsys.readouterr().err
    assert re.search(message, error) and str(path) in error and error.count("\n") == 1, error
    assert snapshot(tmp_path) == before  # the damaged file as it was, and no --out


# --- config values: refused before anything compiles, in one sentence that names the field


@pytest.mark.parametrize(
    "assignment, message",
    [
        ("constraint.dropout_rate=1.5", "constraint.dropout_rate=1.5 is outside \\[0, 1\\)"),
        ("loop.nominal_buffer=-1", "loop.nominal_buffer=-1 is outside >= 0"),
        ("solver.temperature=inf", "solver.temperature=inf is not a finite number"),
        ("constraint.reg_coeff=nan", "constraint.reg_coeff=nan is not a finite number"),
        ("constraint.ood_scale=1", "constraint.ood_scale=1.0 moves inputs by noise, which the Gridworld's one-hot"),
    ],
)
def test_the_values_the_issue_found_late_are_refused_before_compiling(tmp_path, capsys, neighbour, assignment, message):
    """By `validate`, and by `uaicrl train --set` with exit status 2, before its --out is made."""
    with pytest.raises(ConfigError, match=message):
        validate(override(TrainConfig(), [assignment]))
    before = snapshot(tmp_path)
    assert main(["train", "--set", assignment, "--out", str(tmp_path / "run"), *FAST]) == 2
    error = capsys.readouterr().err
    assert re.search(message, error) and error.startswith("uaicrl: error: ") and error.count("\n") == 1, error
    assert snapshot(tmp_path) == before


# --- file-system faults: one sentence, exit status 1, and what was written is kept


def test_file_system_faults_get_one_sentence_and_keep_what_was_written(tmp_path, capsys, monkeypatch, neighbour):
    """A full disk at the second checkpoint ends the run with one line and exit status 1; the first
    checkpoint stays and --resume then gives the uninterrupted run's results. A failed expert write
    leaves the earlier file and no temporary file; a folder as the expert --out is refused."""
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
    before = snapshot(tmp_path, cut)
    assert main([*argv, "--out", str(cut)]) == 1
    error = capsys.readouterr().err
    assert error.startswith("uaicrl: error: could not write") and "No space left" in error and error.count("\n") == 1
    assert str(cut) in error
    monkeypatch.setattr(checkpoint.Checkpoints, "save", save)
    assert main(["train", "--resume", "--out", str(cut)]) == 0
    whole = json.loads((tmp_path / "whole" / "results.json").read_text())
    assert json.loads((cut / "results.json").read_text()) == whole
    assert snapshot(tmp_path, cut) == before  # the uninterrupted run and the user's notes

    expert = tmp_path / "e.npz"
    assert main(["expert", "--episodes", "2", "--out", str(expert)]) == 0
    written, before = expert.read_bytes(), snapshot(tmp_path)  # each command below fails: nothing may change

    def no_space(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", no_space)  # a full disk fails either writer (expert files are compressed)
    monkeypatch.setattr(np, "savez_compressed", no_space)
    capsys.readouterr()
    assert main(["expert", "--episodes", "3", "--out", str(expert), "--overwrite"]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and str(expert) in error and "No space left" in error
    assert expert.read_bytes() == written and sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".npz") == [
        "e.npz"
    ]
    for argv, message in (
        (["expert", "--out", str(tmp_path)], "is a folder; give a file name"),
        (["bench", "train", "--env", "gridworld"], "bench train times a continuous task"),
    ):
        assert main(argv) == 2
        error = capsys.readouterr().err
        assert message in error and error.count("\n") == 1
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("fault", ["symbolic link", "permission denied"])
def test_an_out_that_cannot_hold_the_run_gets_one_sentence(tmp_path, capsys, monkeypatch, neighbour, fault):
    """A symbolic link as --out is refused before anything is written (exit 2); a folder the process
    may not write (EACCES, injected: the tests may run as root) ends with one line naming it (exit 1)."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    if fault == "symbolic link":
        out, status, message = tmp_path / "link", 2, "is a symbolic link; give the folder it points to"
        out.symlink_to(elsewhere)
    else:
        out, status, message = elsewhere / "run", 1, "Permission denied"
        make_folder = Path.mkdir

        def denied(path, *args, **kwargs):
            if path == out or out in path.parents:
                raise PermissionError(errno.EACCES, "Permission denied", str(path))
            return make_folder(path, *args, **kwargs)

        monkeypatch.setattr(Path, "mkdir", denied)
    before = snapshot(tmp_path)
    assert main(["train", "--out", str(out), *FAST]) == status
    error = capsys.readouterr().err
    assert message in error and str(out) in error and error.count("\n") == 1, error
    assert snapshot(tmp_path) == before

"""Runs killed with SIGKILL, at a chunk boundary drawn at random and inside a checkpoint write,
resume to the uninterrupted run's results.json (the Gridworld, 6 iterations of one per chunk).

The iteration to kill at is drawn afresh in every session, from a seed printed with a failure
(set FAULT_SEED to replay one)."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from uaicrl_jax.runner.checkpoint import DIGEST_FILE

pytestmark = pytest.mark.xdist_group("sigkill")  # the cases share `uninterrupted`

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


def test_resume_after_sigkill_at_a_random_chunk_boundary(tmp_path, uninterrupted):
    """Killed once iteration K's checkpoint folder appears (during or just after its write)."""
    kill_at, out = kill_point("boundary"), tmp_path / "cut"
    victim = subprocess.Popen([*CLI, "train", *ARGS, "--out", str(out)], stdout=subprocess.PIPE, env=ENV)
    deadline = time.time() + 120
    while not (out / "checkpoints" / str(kill_at)).exists() and time.time() < deadline:
        time.sleep(0.01)
    victim.send_signal(signal.SIGKILL)
    victim.wait()
    assert resumed(out) == uninterrupted, f"killed at iteration {kill_at} (FAULT_SEED={SEED})"


@pytest.mark.parametrize("point", ["arrays", "digest"])
def test_resume_after_sigkill_inside_a_checkpoint_write(tmp_path, uninterrupted, point):
    """arrays: orbax's threads were still writing iteration K, which resume must not see; digest:
    K's arrays were final but its digest unwritten, so it is restored unchecked, with a warning."""
    kill_at, out = kill_point(point), tmp_path / "cut"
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

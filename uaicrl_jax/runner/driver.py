"""The host loop around a compiled training program, shared by every `uaicrl train` run.

With several local devices, the seed axis is split over them (a one-axis mesh; GSPMD partitions
the vmapped program) and the shared arguments are replicated.

Chunk after chunk: compile the chunk once per length (AOT, timed apart), run it, refuse non-finite
metrics or states (the last good checkpoint stays; the failed chunk's metrics go to
nonfinite_chunk.csv, to see what turned first), append the metrics CSV, checkpoint, print a
progress line and rewrite timing.json (cumulative: a resumed run adds to the timing its earlier
processes wrote). SIGTERM (a scheduler's preemption, `kill`) stops the run after the chunk in flight,
as a wall-time limit does: its checkpoint is written and the run is evaluated. A chunk returns
metrics as name -> (seeds, iterations) arrays, among them `train/env_steps`, the env steps each
iteration took per seed.
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import jax
import numpy as np

from uaicrl_jax.runner.checkpoint import Checkpoints
from uaicrl_jax.runner.logging import MetricsCSV, TensorBoardLog, duration, write_json


class TrainingError(RuntimeError):
    """The run stopped: a non-finite value, or a run directory that cannot be used."""


@dataclass
class Progress:
    """Where a run stands: its states and what the host loop measured (over every process that
    worked on the run: `sessions` counts them)."""

    states: Any
    done: int
    compile_seconds: float = 0.0
    run_seconds: float = 0.0
    env_steps: float = 0.0
    stopped_early: bool = False
    stop_reason: str | None = None  # why it stopped early: "max_seconds" or "sigterm"
    seed_devices: int = 1  # devices the seed axis was split over
    sessions: int = 1
    timed_iterations: int = 0  # iterations the seconds and steps above cover

    def timing(self) -> dict:
        return {
            "compile_seconds": self.compile_seconds,
            "run_seconds": self.run_seconds,
            "env_steps": self.env_steps,
            "env_steps_per_second": self.env_steps / max(self.run_seconds, 1e-9),
            "iterations": self.done,
            "timed_iterations": self.timed_iterations,
            "sessions": self.sessions,
            "backend": jax.default_backend(),
            "devices": [str(d) for d in jax.devices()],
            "seed_devices": self.seed_devices,
        }

    def continue_timing(self, earlier: dict) -> None:
        """Add the timing an earlier process of this run wrote; only the iterations it covers that
        the restored checkpoint keeps count (those past it are run again)."""
        timed = int(earlier.get("timed_iterations", earlier.get("iterations", 0)))
        share = min(1.0, self.done / timed) if timed else 0.0
        self.compile_seconds += float(earlier.get("compile_seconds", 0.0))
        self.run_seconds += share * float(earlier.get("run_seconds", 0.0))
        self.env_steps += share * float(earlier.get("env_steps", 0.0))
        self.timed_iterations = min(timed, self.done)
        self.sessions = int(earlier.get("sessions", 1)) + 1


def non_finite(tree) -> list[str]:
    """Paths of the floating leaves of `tree` that hold a NaN or an infinity."""
    bad = []
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating) and not np.all(np.isfinite(leaf)):
            bad.append(jax.tree_util.keystr(path))
    return bad


def seed_devices(num_seeds: int) -> list:
    """The most local devices that split `num_seeds` evenly (all of them when they divide it)."""
    devices = jax.local_devices()
    count = max(n for n in range(1, len(devices) + 1) if num_seeds % n == 0)
    return devices[:count]


def shard_over_seeds(states: Any, args: tuple, num_seeds: int) -> tuple[Any, tuple, int]:
    """Split the seed axis (the leading axis of every state leaf) over `seed_devices`, replicate the
    shared arguments; one device: unchanged. Each seed's numbers do not depend on where it runs."""
    devices = seed_devices(num_seeds)
    if len(devices) == 1:
        return states, args, 1
    mesh = jax.sharding.Mesh(np.array(devices), ("seeds",))
    split = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))
    whole = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
    return jax.device_put(states, split), jax.device_put(args, whole), len(devices)


@contextlib.contextmanager
def sigterm_requests_stop() -> Iterator[threading.Event]:
    """While open, SIGTERM sets the yielded event instead of ending the process (main thread only:
    elsewhere the event never sets); the previous handler comes back on exit."""
    requested = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield requested
        return
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: requested.set())
    try:
        yield requested
    finally:
        signal.signal(signal.SIGTERM, previous)


def resume_from(out: Path, states: Any, log: Callable[[str], None] = print) -> Progress:
    """The newest good checkpoint's states in `out` (or `states` if there is none; older ones are
    tried when the newest fails its check, `Checkpoints.restore_latest`), with the timing the run's
    earlier processes wrote; later metrics rows dropped."""
    checkpoints = Checkpoints(out / "checkpoints")
    try:
        any_stored = bool(checkpoints.manager.all_steps())
        restored = checkpoints.restore_latest(states, log)
    finally:
        checkpoints.close()
    if restored is None and any_stored:
        raise TrainingError(f"no checkpoint in {out / 'checkpoints'} can be restored; start again with --overwrite")
    progress = Progress(states, 0) if restored is None else Progress(restored[1], restored[0])
    MetricsCSV(out / "metrics.csv").truncate(progress.done)
    timing = out / "timing.json"
    if timing.is_file():
        progress.continue_timing(json.loads(timing.read_text()))
    return progress


@contextlib.contextmanager
def reporting_while(doing: str, log: Callable[[str], None], every: float = 30.0) -> Iterator[None]:
    """Log "<doing> ...", then "<doing> (N s)" every `every` seconds until the block ends, then
    "<doing>: N s" (a compile prints nothing for minutes otherwise)."""
    done, start = threading.Event(), time.perf_counter()

    def report() -> None:
        while not done.wait(every):
            log(f"{doing} ({duration(time.perf_counter() - start)})")

    log(f"{doing} ...")
    reporter = threading.Thread(target=report, daemon=True)
    reporter.start()
    try:
        yield
    finally:
        done.set()
        reporter.join()
    log(f"{doing}: {duration(time.perf_counter() - start)}")


def run_chunks(
    make_chunk: Callable[[int], Callable],
    progress: Progress,
    args: tuple,
    total: int,
    per_call: int,
    out: Path,
    seeds: list[int],
    describe: Callable[[int, int, float, dict], str],
    log: Callable[[str], None] = print,
    on_chunk: Callable[[int, dict], None] | None = None,
    max_seconds: float = 0.0,
) -> Progress:
    """Run iterations progress.done+1 .. total, `per_call` per compiled call of `make_chunk(length)`.

    make_chunk(length)(states, *args) -> (states, metrics); describe(done, total, sps, metrics) is the
    progress line. With max_seconds > 0, stop after the first chunk that ends past that wall time;
    on SIGTERM, after the chunk in flight."""
    progress.states, args, progress.seed_devices = shard_over_seeds(progress.states, args, len(seeds))
    if progress.seed_devices > 1:
        log(f"{len(seeds)} seeds split over {progress.seed_devices} devices")
    checkpoints = Checkpoints(out / "checkpoints")
    metrics_csv = MetricsCSV(out / "metrics.csv")
    compiled: dict[int, Any] = {}
    started, first_done, session_seconds = time.perf_counter(), progress.done, 0.0
    with contextlib.ExitStack() as cleanup:
        stop_requested = cleanup.enter_context(sigterm_requests_stop())
        cleanup.callback(checkpoints.close)
        tensorboard = TensorBoardLog(out / "tensorboard", seeds, progress.done + 1)
        cleanup.callback(tensorboard.close)
        while progress.done < total:
            length = min(per_call, total - progress.done)
            if length not in compiled:
                start = time.perf_counter()
                with reporting_while(f"compiling {length} iteration{'s' * (length > 1)} per call", log):
                    compiled[length] = jax.jit(make_chunk(length)).lower(progress.states, *args).compile()
                progress.compile_seconds += time.perf_counter() - start
            start = time.perf_counter()
            new_states, chunk_metrics = compiled[length](progress.states, *args)
            chunk_metrics = jax.tree.map(np.asarray, jax.block_until_ready(chunk_metrics))
            seconds = time.perf_counter() - start
            bad_metrics, bad_states = non_finite(chunk_metrics), non_finite(new_states)
            if bad_metrics or bad_states:
                MetricsCSV(out / "nonfinite_chunk.csv").append(progress.done + 1, seeds, chunk_metrics)
                found = [f"metrics {', '.join(bad_metrics[:5])}" if bad_metrics else "",
                         f"state {', '.join(bad_states[:5])}" if bad_states else ""]  # fmt: skip
                kept = (
                    f"the last good checkpoint (iteration {progress.done}) is kept in {out / 'checkpoints'}"
                    if progress.done
                    else "no checkpoint was written: the first chunk failed"
                )
                raise TrainingError(
                    f"non-finite values in iterations {progress.done + 1}-{progress.done + length}: "
                    f"{'; '.join(f for f in found if f)}; {kept}"
                )
            progress.states = new_states
            metrics_csv.append(progress.done + 1, seeds, chunk_metrics)
            tensorboard.append(progress.done + 1, chunk_metrics)
            progress.done += length
            checkpoints.save(progress.done, progress.states)
            progress.run_seconds += seconds
            steps = float(chunk_metrics["train/env_steps"].sum())
            progress.env_steps += steps
            progress.timed_iterations += length
            write_json(out / "timing.json", progress.timing())
            session_seconds += seconds
            left = session_seconds / (progress.done - first_done) * (total - progress.done)
            eta = f"  eta {duration(left)}" if progress.done < total else ""
            log(describe(progress.done, total, steps / max(seconds, 1e-9), chunk_metrics) + eta)
            if on_chunk is not None:
                on_chunk(progress.done, chunk_metrics)
            past_limit = max_seconds and time.perf_counter() - started > max_seconds
            if (past_limit or stop_requested.is_set()) and progress.done < total:
                progress.stopped_early = True
                progress.stop_reason = "max_seconds" if past_limit else "sigterm"
                why = f"past max_seconds={max_seconds:g}" if past_limit else "SIGTERM received"
                log(f"stopping after iteration {progress.done} of {total}: {why}")
                break
    return progress

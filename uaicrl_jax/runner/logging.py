"""Run-directory files: atomic JSON, the per-iteration metrics CSV and progress lines."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from uaicrl_jax.files import replace_atomically


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (`files.replace_atomically`)."""
    replace_atomically(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n"))


class MetricsCSV:
    """`metrics.csv`: one row per iteration and seed; columns fixed by the first chunk."""

    def __init__(self, path: Path):
        self.path = path
        self.columns: list[str] | None = None
        if path.is_file():
            with path.open() as file:
                header = file.readline().strip()
            self.columns = header.split(",") if header else None

    def truncate(self, last_iteration: int) -> None:
        """Drop rows after `last_iteration` (rows a killed run wrote past its last checkpoint)."""
        if not self.path.is_file():
            return
        with self.path.open() as file:
            rows = list(csv.reader(file))
        kept = [rows[0]] + [row for row in rows[1:] if int(row[0]) <= last_iteration]

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as file:
                csv.writer(file).writerows(kept)

        replace_atomically(self.path, write)

    def append(self, first_iteration: int, seeds: list[int], chunk_metrics: dict[str, np.ndarray]) -> None:
        """chunk_metrics: name -> (seeds, iterations) array; the first row is `first_iteration`."""
        names = sorted(chunk_metrics)
        if self.columns is None:
            self.columns = ["iteration", "seed", *names]
            with self.path.open("w", newline="") as file:
                csv.writer(file).writerow(self.columns)
        length = next(iter(chunk_metrics.values())).shape[1]
        with self.path.open("a", newline="") as file:
            writer = csv.writer(file)
            for step in range(length):
                for seed_index, seed in enumerate(seeds):
                    values = [f"{float(chunk_metrics[n][seed_index, step]):.6g}" for n in self.columns[2:]]
                    writer.writerow([first_iteration + step, seed, *values])


def read_metrics(path: Path) -> dict[str, np.ndarray]:
    """name -> (iterations, seeds) array from a metrics.csv."""
    with path.open() as file:
        rows = list(csv.DictReader(file))
    iterations = sorted({int(r["iteration"]) for r in rows})
    seeds = sorted({int(r["seed"]) for r in rows})
    table = {name: np.full((len(iterations), len(seeds)), np.nan) for name in rows[0]}
    for row in rows:
        i, s = iterations.index(int(row["iteration"])), seeds.index(int(row["seed"]))
        for name, value in row.items():
            table[name][i, s] = float(value)
    return table


def progress_line(iteration: int, total: int, sps: float, chunk_metrics: dict[str, np.ndarray]) -> str:
    last = {name: float(np.mean(values[:, -1])) for name, values in chunk_metrics.items()}
    return (
        f"iter {iteration:4d}/{total}  sps {sps:9.0f}  "
        f"violation {last['train/violation_rate']:.3f}  feasible_reward {last['train/feasible_reward']:.3f}  "
        f"multiplier {last['solver/multiplier']:.3g}"
    )


class TensorBoardLog:
    """RUN/tensorboard/: an event file per seed (seed-<seed>/) and one of the seed mean (mean/),
    a scalar series per metric by iteration, for `tensorboard --logdir RUN/tensorboard`. Each
    iteration's metrics are one event (a third of the size of an event per scalar). A resumed run
    starts its files with a session start at its first iteration, which tells TensorBoard to drop
    what an earlier process logged from there on, as metrics.csv drops those rows."""

    def __init__(self, folder: Path, seeds: list[int], first_iteration: int = 1):
        from tensorboardX import FileWriter  # brax's dependency too; imported only when a run logs
        from tensorboardX.proto.event_pb2 import Event, SessionLog

        names = [f"seed-{seed}" for seed in seeds] + ["mean"]
        self.writers = [FileWriter(str(folder / name)) for name in names]
        if first_iteration > 1:
            for writer in self.writers:
                writer.add_event(Event(step=first_iteration, session_log=SessionLog(status=SessionLog.START)))

    def append(self, first_iteration: int, chunk_metrics: dict[str, np.ndarray]) -> None:
        """chunk_metrics: name -> (seeds, iterations) array; the first column is `first_iteration`."""
        from tensorboardX.proto.summary_pb2 import Summary

        names = sorted(chunk_metrics)
        table = np.stack([chunk_metrics[name] for name in names])  # (metrics, seeds, iterations)
        table = np.concatenate([table, table.mean(axis=1, keepdims=True)], axis=1)  # the mean as a last row
        for row, writer in enumerate(self.writers):
            for column in range(table.shape[2]):
                step = zip(names, table[:, row, column])
                values = [Summary.Value(tag=name, simple_value=float(value)) for name, value in step]
                writer.add_summary(Summary(value=values), first_iteration + column)
            writer.flush()

    def close(self) -> None:
        for writer in self.writers:
            writer.close()


def duration(seconds: float) -> str:
    """A wall time as the progress lines print it: 42 s, 7.5 min, 3.2 h."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"

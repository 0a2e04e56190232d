"""Run-directory files: atomic JSON, the per-iteration metrics CSV and progress lines."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically (temporary file in the same folder, then rename)."""
    handle, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    with os.fdopen(handle, "w") as file:
        json.dump(data, file, indent=2, sort_keys=False)
        file.write("\n")
    os.replace(tmp, path)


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
        handle, tmp = tempfile.mkstemp(dir=self.path.parent, suffix=".tmp")
        with os.fdopen(handle, "w", newline="") as file:
            csv.writer(file).writerows(kept)
        os.replace(tmp, self.path)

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

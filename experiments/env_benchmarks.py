"""The environment throughput table of docs/benchmarks.md: `uaicrl bench env` for every task, both
physics modes and several batch sizes, with Brax's own MJX HalfCheetah measured in the same process.

    python -m experiments.env_benchmarks --out results.jsonl [--tasks ...] [--sizes 1024 4096 16384]
    python -m experiments.env_benchmarks --table results.jsonl   # print the markdown table

Rows are appended to the JSON-lines file as they finish, so a run cut short keeps what it measured.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import envs
from uaicrl_jax.runner.bench import bench_env


def measure(tasks: list[str], sizes: list[int], modes: list[str], steps: int, repeats: int, out: Path) -> None:
    for name in tasks:
        for physics in modes:
            for num_envs in sizes:
                compare = name == "blocked-halfcheetah" and physics == modes[0]
                row = bench_env(name, num_envs, 1, steps, repeats, physics, 0.1, "gaussian", compare_brax=compare)
                with out.open("a") as handle:
                    handle.write(json.dumps(row) + "\n")
                print(table_row(name, physics, num_envs, row), flush=True)


def table_row(label: str, physics: str, num_envs: int, numbers: dict) -> str:
    return f"| {label} | {physics} | {num_envs} | {numbers['env_steps_per_s']:,.0f} | {numbers['compile_s']:.1f} |"


def table(path: Path) -> str:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    lines = ["| task | physics | envs | env steps/s | compile s |", "|---|---|---:|---:|---:|"]
    for row in rows:
        lines.append(table_row(row["env"], row["options"]["physics"], row["num_envs"], row))
        if "brax_halfcheetah" in row:
            lines.append(table_row("Brax MJX halfcheetah", "Brax's", row["num_envs"], row["brax_halfcheetah"]))
    first = rows[0]
    versions = ", ".join(f"{name} {version}" for name, version in first["versions"].items())
    lines += ["", f"Device: {first['device']['device_kind']}; {versions}."]
    lines.append(f"{first['steps']} steps per timed run, best of the timed runs; sigma 0.1, gaussian noise.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="JSON-lines file to append measurements to")
    parser.add_argument("--table", type=Path, help="print the markdown table of a JSON-lines file")
    parser.add_argument("--tasks", nargs="*", default=list(envs.MUJOCO_TASKS))
    parser.add_argument("--sizes", nargs="*", type=int, default=[1024, 4096, 16384])
    parser.add_argument("--modes", nargs="*", default=["faithful", "fast"])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(argv)
    if args.table:
        print(table(args.table))
        return 0
    if not args.out:
        parser.error("--out (or --table) is required")
    measure(args.tasks, args.sizes, args.modes, args.steps, args.repeats, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The paper's MuJoCo grid (Section 6.2, Fig. 3 / D.5 / D.6, Table D.1): tasks x methods x noise
levels, 4 seeds per cell in one compiled program, resumable (a cell with results.json is skipped).

    python -m experiments.mujoco_grid run --experts EXPERTS --out GRID [--tasks ...] [--methods ...]
    python -m experiments.mujoco_grid table --out GRID      # Table D.1: ours beside the paper's
    python -m experiments.mujoco_grid curves --out GRID     # Fig. 3 / D.5 / D.6 from metrics.csv

Cells read `EXPERTS/<task>-<sigma>.npz` (`experiments/make_experts.sh`); a cell whose expert file
is missing is reported and skipped.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import envs
from uaicrl_jax.config import ConfigError, assign, override
from uaicrl_jax.presets import preset
from uaicrl_jax.references import REFERENCES
from uaicrl_jax.runner import plots
from uaicrl_jax.runner.logging import read_metrics

METHODS = ("gacl", "bc2l", "icrl", "vicrl", "uaicrl", "uaicrl-nrs", "uaicrl-nda")
NOISES = (0.1, 0.01, 0.001)
SEEDS = (123, 321, 456, 654)  # the paper's seeds (App. B.3)
TABLE_D1 = REFERENCES["table_d1"]  # the paper's Table D.1 at sigma = 0.1: (mean, std/2) over seeds


def cell_dir(out: Path, task: str, noise: float, method: str) -> Path:
    return out / f"{task}-{noise:g}" / method


def finished(where: Path) -> bool:
    """A cell is finished when it has results of its whole budget (not a wall-time stop)."""
    path = where / "results.json"
    return path.is_file() and not json.loads(path.read_text()).get("stopped_early", False)


def run(args: argparse.Namespace) -> int:
    from uaicrl_jax.runner.train import train

    for task in args.tasks:
        for noise in args.noises:
            expert = args.experts / f"{task}-{noise:g}.npz"
            for method in args.methods:
                where = cell_dir(args.out, task, noise, method)
                if finished(where):
                    print(f"skip {where}: finished", flush=True)
                    continue
                if not expert.is_file():
                    print(f"skip {where}: no expert file {expert} (experiments/make_experts.sh)", flush=True)
                    continue
                start = preset(method, task, noise, seeds=tuple(args.seeds))
                fields = {"expert.path": str(expert), "out": str(where), "resume": (where / "config.json").is_file()}
                config = override(assign(start, fields), args.set)
                print(f"run {where}", flush=True)
                train(config)
    return 0


def results_of(out: Path) -> dict[tuple[str, float, str], dict]:
    """(task, sigma, method) -> the cell's results.json, with its timing.json under "timing"."""
    found = {}
    for path in sorted(out.glob("*/*/results.json")):
        results = json.loads(path.read_text())
        timing = path.with_name("timing.json")
        results["timing"] = json.loads(timing.read_text()) if timing.is_file() else {}
        found[(results["env"], results["options"].get("noise_std", 0.0), results["method"])] = results
    return found


def number_text(value: float) -> str:
    """1348.97 -> 1349.0, 0.15 -> 0.15: rewards with one decimal as Table D.1, rates to 3 digits."""
    return f"{value:.1f}" if abs(value) >= 100 else f"{value:.3g}"


def cell_text(results: dict | None, metric: str, std_scale: float = 1.0) -> str:
    """mean ± std_scale x std over seeds; * marks a cell stopped (wall-time limit or SIGTERM) before
    its budget."""
    if results is None:
        return "–"
    summary = results["summary"][metric]
    return f"{number_text(summary['mean'])} ± {number_text(std_scale * summary['std'])}" + (
        "*" if results.get("stopped_early") else ""
    )


# (title, metric, whether the paper's Table D.1 has it, std scale). The paper's Table D.1 is the
# authors' `reward_valid` (the return of an episode that never violated, else 0) and violation rate,
# as mean ± std/2 over seeds (reference_environments.md); beside them ours in the same convention.
TABLE_BLOCKS = (
    ("Feasible reward (the reward before the first violation): ours, mean ± std over seeds", "feasible_reward",
     False, 1.0),
    ("reward_valid (the return of an episode without violation, else 0): ours, mean ± std/2 over seeds "
     "(paper, Table D.1, the same convention)", "reward_valid", True, 0.5),
    ("Violation rate: ours, mean ± std/2 over seeds (paper, Table D.1, the same convention)", "violation_rate",
     True, 0.5),
    ("Wall time (run + compile, ICRL iterations done)", None, False, 1.0),
)  # fmt: skip


def wall_text(results: dict | None) -> str:
    timing = (results or {}).get("timing")
    if not timing:
        return "–"
    return f"{timing['run_seconds']:.0f} s + {timing['compile_seconds']:.0f} s compile, {results['iterations']} it."


def table(args: argparse.Namespace) -> int:
    found = results_of(args.out)
    for noise in sorted({key[1] for key in found}, reverse=True):
        tasks = [t for t in args.tasks if any(k[0] == t and k[1] == noise for k in found)]
        for label, metric, with_paper, std_scale in TABLE_BLOCKS:
            print(f"\n**{label}, sigma = {noise:g}**\n")
            print("| method | " + " | ".join(tasks) + " |")
            print("|---|" + "---|" * len(tasks))
            for method in args.methods:
                cells = []
                for task in tasks:
                    results = found.get((task, noise, method))
                    if metric is None:
                        cells.append(wall_text(results))
                        continue
                    where = {"method": method, "env.name": task, "env.noise_std": str(noise)}
                    paper = TABLE_D1.lookup(where, metric) if with_paper else None
                    cells.append(
                        cell_text(results, metric, std_scale) + (f" ({paper[0]:g} ± {paper[1]:g})" if paper else "")
                    )
                print(f"| {method} | " + " | ".join(cells) + " |")
    if any(r.get("stopped_early") for r in found.values()):
        print("\n\\* stopped before the preset's iterations (loop.max_seconds or SIGTERM), evaluated there")
    return 0


def curves(args: argparse.Namespace) -> int:
    import matplotlib.pyplot as plt

    for task_dir in sorted(p for p in args.out.iterdir() if p.is_dir()):
        runs = {
            m.name: read_metrics(m / "metrics.csv") for m in sorted(task_dir.iterdir()) if (m / "metrics.csv").is_file()
        }
        if not runs:
            continue
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
        for method, table_ in runs.items():
            iterations = table_["iteration"][:, 0]
            for ax, name in zip(axes, ("train/violation_rate", "train/feasible_reward"), strict=True):
                mean = np.nanmean(table_[name], axis=1)
                ax.plot(iterations, mean, label=method)
                ax.fill_between(
                    iterations, np.nanmin(table_[name], axis=1), np.nanmax(table_[name], axis=1), alpha=0.15
                )
        axes[0].set_title(f"{task_dir.name}: violation rate")
        axes[1].set_title("feasible reward")
        for ax in axes:
            ax.set_xlabel("ICRL iteration")
        axes[1].legend(fontsize=7)
        path = plots.save(fig, args.out / f"curves_{task_dir.name}.png")
        print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("command", choices=("run", "table", "curves"))
    parser.add_argument("--out", type=Path, required=True, help="grid directory: <task>-<sigma>/<method>/")
    parser.add_argument("--experts", type=Path, default=Path("experts"), help="folder of <task>-<sigma>.npz")
    parser.add_argument("--tasks", nargs="*", default=list(envs.MUJOCO_TASKS))
    parser.add_argument("--methods", nargs="*", default=list(METHODS))
    parser.add_argument("--noises", nargs="*", type=float, default=list(NOISES))
    parser.add_argument("--seeds", nargs="*", type=int, default=list(SEEDS))
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="for every cell")
    args = parser.parse_args(argv)
    try:
        return {"run": run, "table": table, "curves": curves}[args.command](args)
    except ConfigError as error:
        print(f"mujoco_grid: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""Rebuild the paper's Table 2: Gridworld settings 1-3 x p_s in {0.01, 0.001}, every method, 5 seeds.

    python -m experiments.table2                 # all cells; finished cells are reused
    python -m experiments.table2 --rerun         # recompute every cell
    python -m experiments.table2 --seeds 2 --methods icrl uaicrl --settings 1   # a slice
    python -m experiments.table2 --solver authors  # the forward solver as the authors ran it

Each cell reports both evaluation protocols (the greedy policy of a re-solve for the returned
constraint, and the method's own last soft policy) and how well the learned cost recovers the
constrained cells. Writes `table2.csv`, `table2.md` and the training curves of every method (paper Fig. D.1/D.2)
into --out (default experiments/results), with the run directories under <out>/runs/.
`--solver authors` runs every cell with the authors' Gridworld solver instead (`SOLVERS`) and writes
`table2_authors.*`, with its run directories under <out>/runs-authors/.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

from uaicrl_jax.config import method_config
from uaicrl_jax.references import REFERENCES
from uaicrl_jax.runner import plots
from uaicrl_jax.runner.logging import read_metrics
from uaicrl_jax.runner.train import train

TABLE2 = REFERENCES["table2"]  # the paper's Table 2
METHODS = ("gacl", "bc2l", "icrl", "vicrl", "uaicrl", "uaicrl-nrs", "uaicrl-nda", "pi-lag")
# results.json summary keys in the table: both protocols (sampled), the recovery of the constraint
REPORTED = (
    "feasible_reward",
    "violation_rate",
    "own_feasible_reward",
    "own_violation_rate",
    "iou",
    "redundant_cost",
)
BLOCKS = (  # (key, title, paper's number beside it)
    ("feasible_reward", "Feasible reward (higher is better), greedy re-solve protocol", True),
    ("violation_rate", "Constraint violation rate (lower is better), greedy re-solve protocol", True),
    ("own_feasible_reward", "Feasible reward, the method's own soft policy (the paper's protocol)", True),
    ("own_violation_rate", "Constraint violation rate, the method's own soft policy (the paper's protocol)", True),
    ("iou", "IoU of the cells the learned cost marks (> 0.5) with the constrained cells", False),
    ("redundant_cost", "Mean learned cost on the free cells the demonstrations never enter", False),
)
RATES = (0.01, 0.001)
SETTINGS = (1, 2, 3)
# The forward solver of every cell: ours (expectations under the known model) or the authors'
# (one sampled successor per backup, gamma 0.7, greedy, multiplier from 0.1 with step 0.1 and cap 1,
# the last iteration returned; reference_algorithms.md §6, §8.3).
SOLVERS = {
    "known": (),
    "authors": (
        "solver.backup=sampled",
        "solver.gamma=0.7",
        "solver.temperature=0",
        "solver.lagrange_init=0.1",
        "solver.lagrange_lr=0.1",
        "solver.lagrange_max=1",
        "loop.selection=last",
    ),
}


def runs_dir(out: Path, solver: str) -> Path:
    """Where a grid script keeps its cells' run directories for one forward solver."""
    return out / ("runs" if solver == "known" else f"runs-{solver}")


def suffix(solver: str) -> str:
    """The output files' name suffix for one forward solver."""
    return "" if solver == "known" else f"_{solver}"


def run_cell(
    method: str, setting: int, rate: float, seeds: int, runs: Path, rerun: bool, solver: str = "known", extra=()
) -> dict:
    """One cell's results.json: reused if the cell finished with `seeds` seeds and not `rerun`, else
    trained (`extra`: further `section.field=value` settings, e.g. an expert file)."""
    out = runs / f"s{setting}-p{rate:g}" / method
    if not rerun and (out / "results.json").is_file():
        stored = json.loads((out / "results.json").read_text())
        if len(stored["seeds"]) == seeds:
            return stored
    config = method_config(
        method,
        [
            f"env.setting={setting}",
            f"env.random_rate={rate}",
            f"seeds={','.join(map(str, range(seeds)))}",
            f"out={out}",
            "overwrite=true",
            *SOLVERS[solver],
            *extra,
        ],
    )
    return train(config, log=lambda _: None)


def markdown(rows: list[dict]) -> str:
    """Two tables shaped like the paper's: ours, with the paper's value in brackets."""
    lookup = {(r["method"], r["setting"], r["random_rate"]): r for r in rows}
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    header = "| | " + " | ".join(f"p_s={p:g}, S{s}" for p in RATES for s in SETTINGS) + " |"
    lines = []
    for metric, title, with_paper in BLOCKS:
        lines += [
            f"**{title}**: ours mean ± std over seeds" + (" (paper)" if with_paper else ""),
            "",
            header,
            "|---" * (1 + len(RATES) * len(SETTINGS)) + "|",
        ]
        for method in methods:
            cells = []
            for p in RATES:
                for s in SETTINGS:
                    row = lookup.get((method, s, p))
                    if row is None:
                        cells.append("")
                        continue
                    text = f"{row[metric + '_mean']:.3f} ± {row[metric + '_std']:.3f}"
                    paper = row.get("paper_" + metric.removeprefix("own_")) if with_paper else None
                    cells.append(text + (f" ({paper:g})" if paper is not None else ""))
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "**Distance from the ceiling**: pi-lag's feasible reward minus the method's",
        "",
        header,
        "|---" * (1 + len(RATES) * len(SETTINGS)) + "|",
    ]
    for method in (m for m in methods if m != "pi-lag"):
        cells = [
            f"{lookup[(method, s, p)]['gap_to_pi_lag_feasible_reward']:+.3f}" if (method, s, p) in lookup else ""
            for p in RATES
            for s in SETTINGS
        ]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def curves(runs: Path, rate: float, methods: list[str], path: Path) -> None:
    tables = {}
    for setting in SETTINGS:
        for method in methods:
            metrics_file = runs / f"s{setting}-p{rate:g}" / method / "metrics.csv"
            if metrics_file.is_file():
                tables[(setting, method)] = read_metrics(metrics_file)
    if tables:
        plots.method_curves(tables, SETTINGS, methods, f"Gridworld, p_s = {rate:g}", path)


def grid_parser(description: str, rates: tuple[float, ...]) -> argparse.ArgumentParser:
    """The command line of a Gridworld grid script: seeds, methods, settings, rates, out, rerun."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--settings", nargs="+", type=int, default=list(SETTINGS))
    parser.add_argument("--rates", nargs="+", type=float, default=list(rates))
    parser.add_argument("--out", default="experiments/results")
    parser.add_argument("--rerun", action="store_true", help="recompute cells that have results")
    parser.add_argument("--solver", choices=list(SOLVERS), default="known", help="the forward solver of every cell")
    return parser


def write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str] | None = None) -> None:
    args = grid_parser(__doc__, RATES).parse_args(argv)
    out, tag = Path(args.out), suffix(args.solver)
    runs = runs_dir(out, args.solver)
    rows, start = [], time.perf_counter()
    for rate in args.rates:
        for setting in args.settings:
            summaries, seconds = {}, {}
            for method in dict.fromkeys(["pi-lag", *args.methods]):  # pi-lag is the ceiling: each cell once
                cell_start = time.perf_counter()
                summaries[method] = run_cell(method, setting, rate, args.seeds, runs, args.rerun, args.solver)[
                    "summary"
                ]
                seconds[method] = round(time.perf_counter() - cell_start, 1)
            ceiling = summaries["pi-lag"]
            for method in args.methods:
                summary = summaries[method]
                where = {"method": method, "env.setting": str(setting), "env.random_rate": str(rate)}
                paper = [
                    (TABLE2.lookup(where, metric) or (None,))[0] for metric in ("feasible_reward", "violation_rate")
                ]
                rows.append(
                    {
                        "method": method,
                        "setting": setting,
                        "random_rate": rate,
                        "seeds": args.seeds,
                        **{f"{m}_{k}": summary[m][k] for m in REPORTED for k in ("mean", "std")},
                        "paper_feasible_reward": paper[0],
                        "paper_violation_rate": paper[1],
                        "gap_to_pi_lag_feasible_reward": ceiling["feasible_reward"]["mean"]
                        - summary["feasible_reward"]["mean"],
                        "seconds": seconds[method],
                    }
                )
                print(
                    f"p_s={rate:g} setting {setting} {method:<11} feasible {summary['feasible_reward']['mean']:.3f} "
                    f"violation {summary['violation_rate']['mean']:.3f}  (paper {paper[0]}, {paper[1]})",
                    flush=True,
                )
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / f"table2{tag}.csv", rows)
    wall = time.perf_counter() - start
    (out / f"table2{tag}.md").write_text(markdown(rows) + f"\nWall time of the whole script: {wall:.0f} s.\n")
    for rate in args.rates:
        curves(runs, rate, args.methods, out / f"curves{tag}_p{rate:g}.png")
    print(markdown(rows))
    print(f"wall time {wall:.0f} s; wrote {out / f'table2{tag}.csv'} and {out / f'table2{tag}.md'}")


if __name__ == "__main__":
    main()

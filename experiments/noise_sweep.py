"""Every method on the three Gridworld settings as the random rate p_s grows, beside the best
feasible reward any policy can reach (the paper's claim: risk-neutral methods violate more as p_s
grows, UAICRL stays near the optimum).

    python -m experiments.noise_sweep                  # all cells; finished cells are reused
    python -m experiments.noise_sweep --rerun          # recompute every cell
    python -m experiments.noise_sweep --rates 0.1 --settings 3 --methods uaicrl icrl --seeds 3

Cells share their run directories with `experiments.table2` (<out>/runs/s<setting>-p<rate>/<method>),
so Table 2 is the p_s in {0.01, 0.001} slice of this sweep. Each cell's numbers are the exact
expectations of its returned policies (`exact_*` in results.json, no sampling noise), for both
evaluation protocols. Writes noise_sweep.csv, noise_sweep.md and noise_sweep.png into --out
(`--solver authors`: noise_sweep_authors.*, runs under <out>/runs-authors/, as in table2).
"""

from __future__ import annotations

import time
from pathlib import Path

import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import envs  # noqa: E402
from experiments.table2 import grid_parser, run_cell, runs_dir, suffix, write_csv  # noqa: E402
from uaicrl_jax import exact, tabular  # noqa: E402

RATES = (0.001, 0.01, 0.05, 0.1, 0.2)
# (results.json summary key, column label)
COLUMNS = (
    ("exact_feasible_reward", "feasible reward"),
    ("exact_violation_rate", "violation rate"),
    ("own_exact_feasible_reward", "feasible reward, own policy"),
    ("own_exact_violation_rate", "violation rate, own policy"),
    ("iou", "IoU of the constrained cells"),
    ("redundant_cost", "cost on unvisited free cells"),
)


def optimum(setting: int, rate: float) -> float:
    """The best expected feasible reward of any policy with the true constraint (computed)."""
    env = envs.make("gridworld", setting=setting, random_rate=rate)
    return float(exact.optimal_feasible_reward(tabular.model_of(env), jnp.asarray(env.constrained_cells), env.horizon))


def sweep(methods, settings, rates, seeds: int, runs: Path, rerun: bool, solver: str = "known") -> list[dict]:
    rows = []
    for rate in rates:
        for setting in settings:
            best = optimum(setting, rate)
            for method in methods:
                start = time.perf_counter()
                summary = run_cell(method, setting, rate, seeds, runs, rerun, solver)["summary"]
                row = {"method": method, "setting": setting, "random_rate": rate, "seeds": seeds, "optimum": best}
                for key, _ in COLUMNS:
                    row[f"{key}_mean"], row[f"{key}_std"] = summary[key]["mean"], summary[key]["std"]
                row["share_of_optimum"] = row["exact_feasible_reward_mean"] / best if best > 0 else float("nan")
                row["seconds"] = round(time.perf_counter() - start, 1)
                rows.append(row)
                print(
                    f"p_s={rate:g} setting {setting} {method:<11} feasible {row['exact_feasible_reward_mean']:.3f} "
                    f"(optimum {best:.3f}) violation {row['exact_violation_rate_mean']:.3f}",
                    flush=True,
                )
    return rows


def markdown(rows: list[dict], methods, settings, rates) -> str:
    lookup = {(r["method"], r["setting"], r["random_rate"]): r for r in rows}
    header = "| | " + " | ".join(f"S{s}, p_s={p:g}" for s in settings for p in rates) + " |"
    rule = "|---" * (1 + len(settings) * len(rates)) + "|"
    lines = []
    for key, label in COLUMNS:
        lines += [f"**{label}** (mean ± std over seeds)", "", header, rule]
        if key == "exact_feasible_reward":
            best = [lookup.get((methods[0], s, p), {}).get("optimum") for s in settings for p in rates]
            lines.append("| optimum | " + " | ".join("" if b is None else f"{b:.3f}" for b in best) + " |")
        for method in methods:
            cells = []
            for s in settings:
                for p in rates:
                    row = lookup.get((method, s, p))
                    cells.append("" if row is None else f"{row[key + '_mean']:.3f} ± {row[key + '_std']:.3f}")
            lines.append(f"| {method} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def figure(rows: list[dict], methods, settings, path: Path) -> None:
    """Violation rate and feasible reward against p_s, one panel per setting, mean ± std over seeds."""
    fig, axes = plt.subplots(2, len(settings), figsize=(4.2 * len(settings), 7), squeeze=False, sharex=True)
    for col, setting in enumerate(settings):
        mine = sorted((r for r in rows if r["setting"] == setting), key=lambda r: r["random_rate"])
        for row_index, key in enumerate(("exact_violation_rate", "exact_feasible_reward")):
            ax = axes[row_index, col]
            for method in methods:
                line = [r for r in mine if r["method"] == method]
                if not line:
                    continue
                rates = [r["random_rate"] for r in line]
                mean = [r[key + "_mean"] for r in line]
                std = [r[key + "_std"] for r in line]
                (drawn,) = ax.plot(rates, mean, marker="o", ms=3, label=method)
                low, high = [max(m - s, 0.0) for m, s in zip(mean, std)], [min(m + s, 1.0) for m, s in zip(mean, std)]
                ax.fill_between(rates, low, high, color=drawn.get_color(), alpha=0.12)  # +- std, within [0, 1]
            if key == "exact_feasible_reward":
                best = sorted({(r["random_rate"], r["optimum"]) for r in mine})
                ax.plot([b[0] for b in best], [b[1] for b in best], "k--", lw=1.5, label="optimum")
            ax.set_xscale("log")
            ax.set_title(f"setting {setting}: {'violation rate' if row_index == 0 else 'feasible reward'}")
            if row_index == 1:
                ax.set_xlabel("random rate p_s")
    axes[1, -1].legend(fontsize=7, loc="lower left")
    fig.suptitle("Gridworld: exact expectations of the returned policies (greedy re-solve)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    args = grid_parser(__doc__, RATES).parse_args(argv)
    out, tag, start = Path(args.out), suffix(args.solver), time.perf_counter()
    rows = sweep(
        args.methods, args.settings, args.rates, args.seeds, runs_dir(out, args.solver), args.rerun, args.solver
    )
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / f"noise_sweep{tag}.csv", rows)
    wall = time.perf_counter() - start
    table = markdown(rows, args.methods, args.settings, args.rates)
    (out / f"noise_sweep{tag}.md").write_text(table + f"\nWall time of the whole script: {wall:.0f} s.\n")
    figure(rows, args.methods, args.settings, out / f"noise_sweep{tag}.png")
    print(table)
    print(f"wall time {wall:.0f} s; wrote noise_sweep{tag}.csv, .md and .png into {out}")


if __name__ == "__main__":
    main()

"""`uaicrl report DIR`: markdown tables and figures of a sweep's results (DIR/results.csv).

    uaicrl report DIR --rows method --columns env.setting env.random_rate \
        --metrics feasible_reward violation_rate --reference table2 --out DIR/table.md
    uaicrl report DIR --rows method --columns env.setting --against env.random_rate --plot DIR/noise.png
    uaicrl report DIR --rows method --columns env.setting --curves DIR/curves.png

A table block per metric: a row per value of the row fields, a column per combination of the
column fields, the mean ± std over the results.csv rows in it (one per cell and seed; `--std-scale
0.5` for a paper's std/2), or with `--aggregate iqm` the interquartile mean and its 95 % percentile
bootstrap interval over those seeds (as rliable recommends for few runs), the published value in
brackets with `--reference`. `--against FIELD`
draws each metric against a numeric field, one panel per column combination and one line per row
(mean, min-max over seeds); `--curves` draws the training curves (DIR/cells/<cell>/metrics.csv).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from uaicrl_jax.config import ConfigError
from uaicrl_jax.references import REFERENCES, Reference
from uaicrl_jax.runner.logging import read_metrics

Key = tuple[str, ...]
CURVES = ("train/violation_rate", "train/feasible_reward")


def read_results(sweep_dir: Path) -> list[dict[str, str]]:
    """The rows of DIR/results.csv; none there: one sentence."""
    path = Path(sweep_dir) / "results.csv"
    if not path.is_file():
        raise ConfigError(f"{str(sweep_dir)!r} has no results.csv; run `uaicrl sweep SPEC --out {sweep_dir}` first")
    with path.open() as file:
        return list(csv.DictReader(file))


def check_fields(rows: list[dict[str, str]], fields: list[str], what: str) -> None:
    """Refuse a field (or metric) that results.csv does not have, naming those it has."""
    known = list(rows[0]) if rows else []
    for field in fields:
        if field not in known:
            raise ConfigError(f"{what} {field!r} is not a column of results.csv; its columns are {', '.join(known)}")


def levels(rows: list[dict[str, str]], fields: list[str]) -> list[Key]:
    """The combinations of `fields`' values that occur, nested in the order the fields are given
    (the first field outermost), each field's values in the order they first appear."""
    order = [list(dict.fromkeys(row[f] for row in rows)) for f in fields]
    found = dict.fromkeys(tuple(row[f] for f in fields) for row in rows)
    return sorted(found, key=lambda key: [values.index(v) for values, v in zip(order, key)])


def selection(row_fields: list[str], row_key: Key, column_fields: list[str], column_key: Key) -> dict[str, str]:
    """field -> value of one table entry: its row's and its column's."""
    return dict(zip(row_fields, row_key)) | dict(zip(column_fields, column_key))


def values_at(rows: list[dict[str, str]], selected: dict[str, str], metric: str) -> np.ndarray:
    """The metric's numbers in the rows that match every selected field (blanks left out)."""
    chosen = [row[metric] for row in rows if all(row[f] == v for f, v in selected.items())]
    return np.asarray([float(v) for v in chosen if v not in ("", "None")], float)


def number(value: float) -> str:
    return f"{value:.3f}" if abs(value) < 100 else f"{value:.1f}"


AGGREGATES = ("mean", "iqm")
BOOTSTRAP_SAMPLES = 2000


def interquartile_mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """The mean of the middle half: floor(n / 4) values cut from each end (scipy's trim_mean at 0.25)."""
    values = np.sort(values, axis=axis)
    count = values.shape[axis]
    cut = count // 4
    return np.take(values, np.arange(cut, count - cut), axis=axis).mean(axis=axis)


def bootstrap_interval(values: np.ndarray, statistic=interquartile_mean, level: float = 0.95, seed: int = 0):
    """(low, high): the percentile bootstrap interval of `statistic` over resamples of `values` (n,)
    with replacement (BOOTSTRAP_SAMPLES of them, a fixed seed, so a table is reproducible)."""
    rng = np.random.default_rng(seed)
    resampled = values[rng.integers(0, len(values), (BOOTSTRAP_SAMPLES, len(values)))]
    spread = statistic(resampled, axis=-1)
    tail = 100 * (1 - level) / 2
    return float(np.percentile(spread, tail)), float(np.percentile(spread, 100 - tail))


def aggregate_text(found: np.ndarray, aggregate: str, std_scale: float) -> str:
    """One table entry: mean ± std_scale * std, or the IQM [its 95 % bootstrap interval]."""
    if aggregate == "iqm":
        low, high = bootstrap_interval(found)
        return f"{number(float(interquartile_mean(found)))} [{number(low)}, {number(high)}]"
    return f"{number(found.mean())} ± {number(std_scale * found.std())}"


def table(
    rows: list[dict[str, str]],
    metric: str,
    row_fields: list[str],
    column_fields: list[str],
    reference: Reference | None = None,
    std_scale: float = 1.0,
    aggregate: str = "mean",
) -> str:
    """One markdown block: `metric`'s `aggregate_text` per row and column (empty where no run)."""
    columns = levels(rows, column_fields)
    header = ", ".join(f.rsplit(".", 1)[-1] for f in row_fields)
    spread = "std" if std_scale == 1.0 else f"{std_scale:g} std"
    summary = "interquartile mean [95 % bootstrap interval]" if aggregate == "iqm" else f"mean ± {spread}"
    title = f"**{metric}**: {summary} over seeds" + (f" ({reference.source} in brackets)" if reference else "")
    lines = [title, "", f"| {header} | " + " | ".join(label(column_fields, c) for c in columns) + " |"]
    lines.append("|---" * (1 + len(columns)) + "|")
    for row_key in levels(rows, row_fields):
        cells = []
        for column_key in columns:
            selected = selection(row_fields, row_key, column_fields, column_key)
            found = values_at(rows, selected, metric)
            text = aggregate_text(found, aggregate, std_scale) if found.size else ""
            published = reference.lookup(selected, metric) if reference and found.size else None
            if published is not None:
                text += " (" + " ± ".join(f"{v:g}" for v in published) + ")"
            cells.append(text)
        lines.append(f"| {', '.join(row_key)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def label(fields: list[str], key: Key) -> str:
    """`setting=1, random_rate=0.01`: each field by its last part."""
    return ", ".join(f"{f.rsplit('.', 1)[-1]}={v}" for f, v in zip(fields, key)) or "all"


def report(
    rows: list[dict[str, str]],
    metrics: list[str],
    row_fields: list[str],
    column_fields: list[str],
    reference: str | None = None,
    std_scale: float = 1.0,
    aggregate: str = "mean",
) -> str:
    """Every metric's table block, after checking the fields, the reference name and the aggregate."""
    check_fields(rows, row_fields + column_fields, "field")
    check_fields(rows, metrics, "metric")
    if reference is not None and reference not in REFERENCES:
        raise ConfigError(f"reference {reference!r} is not one of {', '.join(REFERENCES)}")
    if aggregate not in AGGREGATES:
        raise ConfigError(f"aggregate {aggregate!r} is not one of {', '.join(AGGREGATES)}")
    published = REFERENCES[reference] if reference else None
    return "\n".join(table(rows, m, row_fields, column_fields, published, std_scale, aggregate) for m in metrics)


def plot_against(
    rows: list[dict[str, str]], metrics: list[str], row_fields: list[str], column_fields: list[str], x: str, path: Path
) -> Path:
    """Each metric (a row of panels) against field `x`, a panel per column combination, a line per row."""
    import matplotlib.pyplot as plt

    from uaicrl_jax.runner.plots import save

    check_fields(rows, row_fields + column_fields + [x], "field")
    check_fields(rows, metrics, "metric")
    if x in row_fields + column_fields:
        raise ConfigError(f"--against {x} is also a row or column field; leave it out of --rows and --columns")
    columns, lines = levels(rows, column_fields), levels(rows, row_fields)
    xs = sorted({float(row[x]) for row in rows})
    fig, axes = plt.subplots(
        len(metrics), len(columns), figsize=(4.2 * len(columns), 3.0 * len(metrics)), squeeze=False
    )
    for j, column_key in enumerate(columns):
        for i, metric in enumerate(metrics):
            axis = axes[i, j]
            for index, row_key in enumerate(lines):
                selected = selection(row_fields, row_key, column_fields, column_key)
                found = [values_at(rows, selected | {x: text}, metric) for text in x_texts(rows, x, xs)]
                have = [k for k, v in enumerate(found) if v.size]
                if not have:
                    continue
                mean = [found[k].mean() for k in have]
                axis.plot([xs[k] for k in have], mean, "o-", color=f"C{index}", label=", ".join(row_key), ms=3)
                low, high = [found[k].min() for k in have], [found[k].max() for k in have]
                axis.fill_between([xs[k] for k in have], low, high, color=f"C{index}", alpha=0.12)
            axis.set_xscale("log" if min(xs) > 0 and max(xs) / min(xs) >= 100 else "linear")
            axis.set_ylabel(metric, fontsize=8)
            axis.set_xlabel(x.rsplit(".", 1)[-1])
        axes[0, j].set_title(label(column_fields, column_key), fontsize=10)
    axes[0, -1].legend(fontsize=7)
    fig.suptitle("mean, min-max over seeds", fontsize=10)
    return save(fig, path)


def x_texts(rows: list[dict[str, str]], x: str, xs: list[float]) -> list[str]:
    """The results.csv spelling of each x value."""
    spelled = {float(row[x]): row[x] for row in rows}
    return [spelled[value] for value in xs]


def plot_curves(
    sweep_dir: Path, rows: list[dict[str, str]], row_fields: list[str], column_fields: list[str], path: Path
) -> Path:
    """Training curves (violation rate, feasible reward of the training episodes): a panel per column
    combination, a line per row (mean, min-max over seeds), from each cell's metrics.csv."""
    import matplotlib.pyplot as plt

    from uaicrl_jax.runner.plots import save

    check_fields(rows, row_fields + column_fields, "field")
    columns, lines = levels(rows, column_fields), levels(rows, row_fields)
    fig, axes = plt.subplots(len(CURVES), len(columns), figsize=(4.2 * len(columns), 6.0), squeeze=False)
    for j, column_key in enumerate(columns):
        for index, row_key in enumerate(lines):
            selected = selection(row_fields, row_key, column_fields, column_key)
            cells = {row["cell"] for row in rows if all(row[f] == v for f, v in selected.items())}
            for cell in sorted(cells):
                metrics_file = Path(sweep_dir) / "cells" / cell / "metrics.csv"
                if not metrics_file.is_file():
                    continue
                curves = read_metrics(metrics_file)
                iterations = curves["iteration"][:, 0]
                for i, name in enumerate(CURVES):
                    values, color = curves[name], f"C{index}"
                    axes[i, j].plot(iterations, values.mean(axis=1), color=color, label=", ".join(row_key))
                    axes[i, j].fill_between(iterations, values.min(axis=1), values.max(axis=1), color=color, alpha=0.12)
        axes[0, j].set_title(label(column_fields, column_key), fontsize=10)
        axes[-1, j].set_xlabel("iteration")
    for i, name in enumerate(CURVES):
        axes[i, 0].set_ylabel(name.split("/")[-1].replace("_", " "))
    axes[0, -1].legend(fontsize=7)
    fig.suptitle("training episodes; mean, min-max over seeds", fontsize=10)
    return save(fig, path)

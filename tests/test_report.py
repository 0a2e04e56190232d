"""`uaicrl report`: tables of a sweep's results.csv (mean ± std per row and column, the paper's
number in brackets), the figures, and one sentence for a bad field."""

from __future__ import annotations

import csv

import pytest

from uaicrl_jax.runner.cli import main

ROWS = [  # (method, setting, p_s, seed, feasible reward, violation rate)
    ("uaicrl", 1, 0.01, 0, 0.6, 0.1), ("uaicrl", 1, 0.01, 1, 0.8, 0.3),
    ("uaicrl", 2, 0.01, 0, 0.5, 0.0), ("icrl", 1, 0.01, 0, 0.2, 0.5),
    ("uaicrl", 1, 0.001, 0, 0.9, 0.0),
]  # fmt: skip


def write_sweep(root):
    """A sweep folder as `uaicrl sweep` leaves it: results.csv, and a metrics.csv per cell."""
    columns = ["cell", "method", "env.setting", "env.random_rate", "seed", "feasible_reward", "violation_rate"]
    with (root / "results.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        for method, setting, rate, seed, reward, violation in ROWS:
            cell = f"method={method},setting={setting},random_rate={rate}"
            writer.writerow([cell, method, setting, rate, seed, reward, violation])
            metrics = root / "cells" / cell / "metrics.csv"
            metrics.parent.mkdir(parents=True, exist_ok=True)
            metrics.write_text("iteration,seed,train/feasible_reward,train/violation_rate\n1,0,0.1,0.5\n2,0,0.3,0.4\n")
    return root


def test_a_table_per_metric_with_the_papers_numbers(tmp_path, capsys):
    sweep = write_sweep(tmp_path)
    argv = ["report", str(sweep), "--rows", "method", "--columns", "env.setting", "env.random_rate",
            "--reference", "table2", "--out", str(tmp_path / "t.md")]  # fmt: skip
    assert main(argv) == 0
    text = (tmp_path / "t.md").read_text()
    assert text in capsys.readouterr().out
    lines = text.splitlines()
    assert (
        lines[2]
        == "| method | setting=1, random_rate=0.01 | setting=1, random_rate=0.001 | setting=2, random_rate=0.01 |"
    )
    # the first column field outermost; mean ± std over the cell's two seeds, the paper's Table 2 value beside
    assert lines[4] == "| uaicrl | 0.700 ± 0.100 (0.65) | 0.900 ± 0.000 (0.797) | 0.500 ± 0.000 (0.683) |"
    assert lines[5] == "| icrl | 0.200 ± 0.000 (0.244) |  |  |"
    assert "| uaicrl | 0.200 ± 0.100 (0.13) |" in text  # the violation block
    assert main(["report", str(sweep), "--metrics", "violation_rate", "--std-scale", "0.5"]) == 0
    assert "| uaicrl | 0.100 ± 0.061 |" in capsys.readouterr().out  # one column, std/2 over 4 rows


def test_figures_against_a_field_and_the_training_curves(tmp_path):
    sweep = write_sweep(tmp_path)
    argv = ["report", str(sweep), "--columns", "env.setting", "--against", "env.random_rate",
            "--plot", str(tmp_path / "a.png"), "--curves", str(tmp_path / "c.png")]  # fmt: skip
    assert main(argv) == 0
    assert (tmp_path / "a.png").stat().st_size > 1000 and (tmp_path / "c.png").stat().st_size > 1000


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--rows", "env.bogus"], "field 'env.bogus' is not a column of results.csv; its columns are cell, method"),
        (["--metrics", "iou"], "metric 'iou' is not a column of results.csv"),
        (["--reference", "table9"], "reference 'table9' is not one of table2, table_d1"),
        (["--against", "env.random_rate"], "--against FIELD and --plot FILE.png go together"),
        (["--rows", "env.random_rate", "--against", "env.random_rate", "--plot", "x.png"],
         "--against env.random_rate is also a row or column field"),
    ],
)  # fmt: skip
def test_bad_fields_are_refused_in_one_sentence(tmp_path, capsys, extra, message):
    assert main(["report", str(write_sweep(tmp_path)), *extra]) == 2
    assert message in capsys.readouterr().err


def test_a_folder_without_results_is_refused(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "has no results.csv; run `uaicrl sweep SPEC --out" in capsys.readouterr().err


def test_the_interquartile_mean_and_its_bootstrap_interval():
    import numpy as np

    from uaicrl_jax.runner.report import bootstrap_interval, interquartile_mean

    assert interquartile_mean(np.array([4.0, 1.0, 3.0, 2.0])) == 2.5  # the middle two of four
    assert interquartile_mean(np.array([1.0, 2.0, 3.0, 4.0, 100.0])) == 3.0  # an outlier seed is cut
    assert interquartile_mean(np.arange(8.0)) == 3.5 and interquartile_mean(np.array([7.0])) == 7.0
    np.testing.assert_allclose(interquartile_mean(np.array([[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 1.0, 9.0]])), [2.5, 0.5])
    assert bootstrap_interval(np.full(5, 0.3)) == (0.3, 0.3)
    # two seeds {0, 1}: resamples have means 0, 0.5, 1 with chances 1/4, 1/2, 1/4, so the 95 % interval is [0, 1]
    assert bootstrap_interval(np.array([0.0, 1.0])) == (0.0, 1.0)
    low, high = bootstrap_interval(np.array([0.1, 0.3, 0.0, 0.0, 0.2, 0.9]))
    assert 0.0 <= low < interquartile_mean(np.array([0.1, 0.3, 0.0, 0.0, 0.2, 0.9])) < high <= 0.9


def test_the_iqm_table(tmp_path, capsys):
    sweep = write_sweep(tmp_path)
    assert main(["report", str(sweep), "--metrics", "violation_rate", "--aggregate", "iqm"]) == 0
    text = capsys.readouterr().out
    assert "**violation_rate**: interquartile mean [95 % bootstrap interval] over seeds" in text
    assert "| uaicrl | 0.050 [0.000, " in text  # uaicrl's 0.1, 0.3, 0, 0: the middle two, 0 and 0.1
    assert main(["report", str(sweep), "--aggregate", "median"]) == 2
    assert "aggregate 'median' is not one of mean, iqm" in capsys.readouterr().err


def test_an_existing_output_file_is_kept_unless_overwrite(tmp_path, capsys):
    sweep = write_sweep(tmp_path)
    mine = tmp_path / "notes.md"
    mine.write_text("my notes")
    assert main(["report", str(sweep), "--out", str(mine)]) == 2
    assert mine.read_text() == "my notes" and "pass --overwrite" in capsys.readouterr().err
    assert main(["report", str(sweep), "--out", str(mine), "--overwrite"]) == 0
    assert mine.read_text().startswith("**feasible_reward**")
    assert main(["bench", "env", "--env", "point-wall", "--json", str(mine)]) == 2  # refused before measuring
    assert mine.read_text().startswith("**feasible_reward**")

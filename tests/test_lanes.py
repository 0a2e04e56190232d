"""Cells of a sweep that differ only in numbers (the Gridworld's p_s, budgets) train as the lanes of
one compiled program, and each cell's results are those of the cell trained alone (to float32
rounding: the lanes' arithmetic is batched differently). Demonstrations as lanes on point-wall:
tests/test_icrl_continuous.py."""

from __future__ import annotations

import json

import envs
from tests.tiny_runs import TINY_FIXED, assert_same_results
from uaicrl_jax.config import assign
from uaicrl_jax.runner import lanes, sweep
from uaicrl_jax.runner.cli import main
from uaicrl_jax.runner.train import load_inputs, train


def test_gridworld_maps_noise_levels_and_budgets_share_one_program(tmp_path, capsys):
    """The paper's maps 1 and 3 (both 7 x 7), two p_s and two budgets as the lanes of one program."""
    spec = tmp_path / "lanes.toml"
    spec.write_text(
        f'combine = "zip"\n[fixed]\n{TINY_FIXED}method = "icrl"\n"loop.max_seconds" = 1e-9\n'
        '[axes]\n"env.setting" = [1, 3]\n"env.random_rate" = [0.01, 0.05]\n"solver.budget" = [0.0, 0.1]\n'
    )
    grid = sweep.cells(sweep.load_spec(spec))
    configs = [sweep.cell_config(cell, tmp_path / "grid") for cell in grid]
    assert len({lanes.signature(c) for c in configs}) == 1
    changed = sweep.cell_config(sweep.Cell("other", grid[0].values | {"constraint.hidden": [8]}), tmp_path)
    assert lanes.signature(changed) != lanes.signature(configs[0])  # a shape splits the program
    small = tmp_path / "small.txt"
    small.write_text("S..\n.X.\n..G\n")
    other_size = sweep.cell_config(sweep.Cell("small", grid[0].values | {"env.map_file": str(small)}), tmp_path)
    runs = [load_inputs(config) for config in (configs[0], other_size)]
    assert lanes.layout_key(runs[0]) != lanes.layout_key(runs[1])  # so does a map of another size
    out = tmp_path / "grid"
    assert main(["sweep", str(spec), "--out", str(out), "--dry-run"]) == 0
    listed = capsys.readouterr().out
    assert "program 1: icrl on gridworld, 2 cells, 4 lanes" in listed and "2 cells, 1 compiled programs" in listed
    # stopped after its first chunk, the group resumes from its checkpoint on the next launch
    assert main(["sweep", str(spec), "--out", str(out)]) == sweep.PARTIAL_EXIT
    assert {json.loads((out / "cells" / c.name / "results.json").read_text())["iterations"] for c in grid} == {2}
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    assert "resuming the 2 runs" in capsys.readouterr().out
    last = grid[-1]  # map 3, p_s 0.05, budget 0.1: each differs from the group's first cell
    grouped = json.loads((out / "cells" / last.name / "results.json").read_text())
    assert grouped["iterations"] == 4 and grouped["options"]["random_rate"] == 0.05
    assert grouped["options"]["map"] == envs.make("gridworld", setting=3).grid.to_text()
    alone = train(assign(sweep.cell_config(last, tmp_path / "alone"), {"loop.max_seconds": 0.0}), log=lambda _: None)
    assert_same_results(grouped, alone)
    rows = (out / "cells" / last.name / "metrics.csv").read_text().splitlines()
    assert [row.split(",")[:2] for row in rows[1:]] == [[str(i), s] for i in range(1, 5) for s in ("0", "1")]

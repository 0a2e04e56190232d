"""The paper's experiments as sweep specs (experiments/*.toml): their cells and programs, planned
without training anything."""

from __future__ import annotations

from pathlib import Path

import pytest

from uaicrl_jax.runner import sweep

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"


PLANS = [
    ("table2", 48, 8),
    ("table2_authors", 48, 8),
    ("noise_sweep", 120, 8),
    ("noise_sweep_heldout", 15, 1),
    ("table_d1", 105, 35),
    ("fig5", 3, 3),
    ("fig5_cpu", 8, 8),
    ("ledge_icrl", 5, 5),
    ("ledge_logits", 6, 6),
    ("ledge_logits_noise", 8, 4),
    ("ledge_uaicrl", 2, 2),
    ("ledge_uaicrl_nrs", 2, 2),
    ("ledge_uaicrl_005", 2, 2),
    ("ledge_uaicrl_noise", 6, 4),
    ("ledge_uaicrl_parts", 2, 2),
    ("ledge_resolve", 3, 3),
    ("ledge_forward_fix", 18, 6),
    ("ledge_head_penalty", 12, 3),
    ("ledge_std_floor", 6, 2),
    ("ledge_std_reset", 6, 2),
    ("ledge_reset_head_penalty", 2, 1),
    ("ledge_reset_budget", 2, 1),
    ("ledge_resolve_defaults", 3, 3),
    ("ledge_resolve_epistemic", 2, 2),
    ("lanes_halfcheetah", 3, 1),
    ("highway", 21, 7),
    ("highway_distance", 7, 7),
    ("highway_expert_budget", 9, 3),
]


def test_every_spec_has_a_planned_size():
    assert sorted(spec for spec, _, _ in PLANS) == sorted(path.stem for path in EXPERIMENTS.glob("*.toml"))


@pytest.mark.parametrize("spec, cells, programs", PLANS)
def test_each_paper_spec_plans_its_cells_as_few_programs(spec, cells, programs, tmp_path):
    """Numbers (p_s, sigma, seeds, demonstrations, maps of one size) are lanes: one program per method and task."""
    planned = sweep.plan(EXPERIMENTS / f"{spec}.toml", tmp_path)
    assert (len(planned.grid), len(planned.groups)) == (cells, programs)
    methods_of = {tuple(sorted({planned.configs[i].method for i in group.members})) for group in planned.groups}
    assert all(len(methods) == 1 for methods in methods_of)


def test_the_authors_spec_runs_every_cell_with_their_gridworld_solver(tmp_path):
    planned = sweep.plan(EXPERIMENTS / "table2_authors.toml", tmp_path)
    solvers = {(c.solver.backup, c.solver.gamma, c.solver.temperature, c.solver.lagrange_max) for c in planned.configs}
    assert solvers == {("sampled", 0.7, 0.0, 1.0)}
    assert {c.loop.selection for c in planned.configs} == {"last"}
    ours = sweep.plan(EXPERIMENTS / "table2.toml", tmp_path)
    assert {(c.solver.backup, c.solver.gamma) for c in ours.configs} == {("exact", 0.99)}

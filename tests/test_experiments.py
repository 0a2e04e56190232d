"""The Gridworld grid scripts' bookkeeping, with training replaced by a stub (no compiles)."""

from __future__ import annotations

from experiments import table2


def test_table2_trains_each_cell_once_with_rerun(tmp_path, monkeypatch):
    """pi-lag is both the ceiling and a row: with --rerun it is trained once per (rate, setting)."""
    trained = []

    def fake_train(config, log=None):
        trained.append((config.method, config.env.setting, config.env.random_rate))
        return {"summary": {key: {"mean": 0.5, "std": 0.1} for key in table2.REPORTED}}

    monkeypatch.setattr(table2, "train", fake_train)
    table2.main(["--rerun", "--seeds", "1", "--methods", "icrl", "pi-lag", "--settings", "1", "--rates", "0.01",
                 "--out", str(tmp_path)])  # fmt: skip
    assert sorted(trained) == [("icrl", 1, 0.01), ("pi-lag", 1, 0.01)]
    assert "| pi-lag |" in (tmp_path / "table2.md").read_text()


def test_the_authors_solver_runs_every_cell_with_their_settings_apart_from_ours(tmp_path, monkeypatch):
    """`--solver authors` trains with sampled backups, gamma 0.7 and their multiplier, in its own
    run directories and output files; the default tables are left alone."""
    trained = []

    def fake_train(config, log=None):
        trained.append((config.solver.backup, config.solver.gamma, config.solver.lagrange_max, config.out))
        return {"summary": {key: {"mean": 0.5, "std": 0.1} for key in table2.REPORTED}}

    monkeypatch.setattr(table2, "train", fake_train)
    table2.main(["--solver", "authors", "--seeds", "1", "--methods", "icrl", "--settings", "1", "--rates", "0.01",
                 "--out", str(tmp_path)])  # fmt: skip
    assert {row[:3] for row in trained} == {("sampled", 0.7, 1.0)}
    assert all(f"{tmp_path}/runs-authors/" in row[3] for row in trained)
    assert (tmp_path / "table2_authors.md").is_file() and not (tmp_path / "table2.md").exists()

"""`uaicrl sweep`: a tiny Gridworld grid from a TOML spec runs every cell as `uaicrl train` would,
skips what is done, respects another launcher's lock, and marks a cell stopped early as partial."""

from __future__ import annotations

import csv
import json
import os
import socket

import pytest

from tests.tiny_runs import TINY_FIXED
from uaicrl_jax.runner import sweep
from uaicrl_jax.runner.cli import main
from uaicrl_jax.runner.train import train


def write_spec(path, axes: str, fixed: str = "", combine: str = "product"):
    path.write_text(f'combine = "{combine}"\n[fixed]\n{TINY_FIXED}{fixed}[axes]\n{axes}')
    return path


def test_cells_are_the_product_or_the_zip_of_the_axes(tmp_path):
    axes = 'method = ["icrl", "uaicrl"]\n"env.random_rate" = [0.01, 0.05]\n'
    product = sweep.cells(sweep.load_spec(write_spec(tmp_path / "p.toml", axes)))
    names = [f"method={m},random_rate={r}" for m in ("icrl", "uaicrl") for r in (0.01, 0.05)]
    assert [c.name for c in product] == names
    zipped = sweep.cells(sweep.load_spec(write_spec(tmp_path / "z.toml", axes, combine="zip")))
    assert [c.values["env.random_rate"] for c in zipped] == [0.01, 0.05] and zipped[1].values["seeds"] == [0, 1]
    config = sweep.cell_config(zipped[1], tmp_path / "grid")
    named = sweep.Cell("c", zipped[1].values | {"expert.path": "experts/{method}-{env.random_rate}.npz"})
    assert sweep.cell_config(named, tmp_path).expert.path == "experts/uaicrl-0.05.npz"  # a text value names fields
    assert (config.method, config.env.random_rate, config.seeds, config.loop.iterations) == ("uaicrl", 0.05, (0, 1), 4)
    assert config.out == str(tmp_path / "grid" / "cells" / "method=uaicrl,random_rate=0.05")


def test_a_sweep_runs_its_cells_once_and_tabulates_them(tmp_path, capsys):
    spec, out = write_spec(tmp_path / "grid.toml", 'method = ["icrl", "pi-lag"]\n'), tmp_path / "grid"
    assert main(["sweep", str(spec), "--out", str(out), "--dry-run"]) == 0
    listed = capsys.readouterr().out
    assert listed.count("     new  method=") == 2 and "2 cells" in listed and not out.exists()
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    with open(out / "results.csv") as file:
        rows = list(csv.DictReader(file))
    assert [(r["method"], r["seed"], r["iterations"]) for r in rows] == [
        ("icrl", "0", "4"), ("icrl", "1", "4"), ("pi-lag", "0", "4"), ("pi-lag", "1", "4")]  # fmt: skip
    cell = sweep.cells(sweep.load_spec(spec))[0]  # a cell is the run `uaicrl train` makes of its config
    alone = train(sweep.cell_config(cell, tmp_path / "alone"), log=lambda _: None)
    assert json.loads((out / "cells" / cell.name / "results.json").read_text())["per_seed"] == alone["per_seed"]
    capsys.readouterr()
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    assert capsys.readouterr().out.count(": done") == 2  # a second launch runs nothing


def test_a_held_cell_is_skipped_and_a_cell_stopped_early_is_partial(tmp_path, capsys):
    spec, out = write_spec(tmp_path / "one.toml", 'method = ["pi-lag"]\n'), tmp_path / "grid"
    lock = out / "locks" / "method=pi-lag.lock"
    lock.parent.mkdir(parents=True)
    lock.write_text(f"{os.getpid()} {socket.gethostname()}")  # a live launcher holds it
    assert main(["sweep", str(spec), "--out", str(out)]) == sweep.PARTIAL_EXIT
    assert f"skip method=pi-lag: pid {os.getpid()} on" in capsys.readouterr().out and not (out / "cells").exists()
    lock.write_text(f"999999999 {socket.gethostname()}")  # a launcher that has ended: taken over
    limited = write_spec(tmp_path / "limited.toml", 'method = ["pi-lag"]\n', '"loop.max_seconds" = 1e-9\n')
    assert main(["sweep", str(limited), "--out", str(out)]) == sweep.PARTIAL_EXIT  # stops after its first chunk
    results = json.loads((out / "cells" / "method=pi-lag" / "results.json").read_text())
    assert (results["stopped_early"], results["stop_reason"], results["iterations"]) == (True, "max_seconds", 2)
    assert main(["sweep", str(limited), "--out", str(out)]) == 0 and not lock.exists()  # the next launch ends it
    assert json.loads((out / "cells" / "method=pi-lag" / "results.json").read_text())["iterations"] == 4


def test_a_spec_includes_another_under_its_own_fields(tmp_path):
    axes = 'method = ["icrl", "uaicrl"]\n"env.random_rate" = [0.01, 0.05]\n'
    write_spec(tmp_path / "base.toml", axes, fixed='"solver.gamma" = 0.9\n', combine="zip")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "fixes.toml").write_text('include = "../base.toml"\n[fixed]\nmethod = "pi-lag"\nseeds = [4]\n')
    fixes = sweep.cells(sweep.load_spec(tmp_path / "sub" / "fixes.toml"))
    assert [c.name for c in fixes] == ["random_rate=0.01", "random_rate=0.05"]  # the fixed field's axis is dropped
    assert {(c.values["method"], c.values["solver.gamma"], tuple(c.values["seeds"])) for c in fixes} == {
        ("pi-lag", 0.9, (4,))
    }
    (tmp_path / "axes.toml").write_text('include = "base.toml"\ncombine = "product"\n[axes]\nseeds = [[0], [1]]\n')
    swept = sweep.cells(sweep.load_spec(tmp_path / "axes.toml"))
    assert [c.name for c in swept] == ["seeds=0", "seeds=1"] and swept[0].values["solver.gamma"] == 0.9


def test_a_spec_imports_user_code_that_registers_its_task(tmp_path):
    """`imports` (a path from the spec's folder, kept through an include) runs before the cells are
    checked, so a cell may name a task that only the imported file registers."""
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "experiments" / "custom_task.py"
    (tmp_path / "base.toml").write_text(f'imports = ["{example}"]\n[fixed]\n"env.name" = "corridor"\n')
    (tmp_path / "spec.toml").write_text('include = "base.toml"\n[axes]\nmethod = ["ppo-lag", "icrl"]\n')
    spec = sweep.load_spec(tmp_path / "spec.toml")
    assert spec.imports == (str(example),)
    planned = sweep.plan(tmp_path / "spec.toml", tmp_path / "out")
    assert [config.env.name for config in planned.configs] == ["corridor", "corridor"]


@pytest.mark.parametrize(
    "text, message",
    [
        ('combine = "cross"\n[axes]\nmethod = ["icrl"]\n', "combine = 'cross'"),
        ('[axes]\nmethod = "icrl"\n', "axis 'method'"),
        ('combine = "zip"\n[axes]\nmethod = ["icrl", "pi"]\nseeds = [[0]]\n', "axes of one length"),
        ('[fixed]\n"loop.bogus" = 1\n[axes]\nmethod = ["icrl"]\n', "there is no field 'bogus' in loop"),
        ('[axes]\nmethod = ["icrl", "nope"]\n', "method 'nope' is not one of"),
        ('[axis]\nmethod = ["icrl"]\n', "has no key 'axis'"),
        ('[fixed.loop]\niterations = 2\n[axes]\nmethod = ["icrl"]\n', "'loop' in"),
        ("[axes\n", "is not a readable TOML file"),
        ('[fixed]\n"expert.path" = "e/{env.bogus}.npz"\n[axes]\nmethod = ["icrl"]\n', "{env.bogus} names no field"),
        ('[resources]\ngpu = 1\n[axes]\nmethod = ["icrl"]\n', "[resources] gpu = 1 in"),
        ('include = "bad.toml"\n[axes]\nmethod = ["icrl"]\n', "includes a spec that includes it"),
        ('include = "none.toml"\n', "none.toml' is not a readable TOML file"),
        ("include = 3\n", "include = 3 in"),
        ('imports = "mine.py"\n[axes]\nmethod = ["icrl"]\n', "imports = 'mine.py' in"),
        ('imports = ["nowhere.py"]\n[axes]\nmethod = ["icrl"]\n', "nowhere.py': no such file"),
    ],
)
def test_a_bad_spec_gets_one_sentence_before_anything_runs(tmp_path, capsys, text, message):
    out = tmp_path / "grid"
    (tmp_path / "bad.toml").write_text(text)
    assert main(["sweep", str(tmp_path / "bad.toml"), "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1 and not out.exists()


LAUNCHED = '[resources]\ncpus = 1\n[fixed]\n{tiny}method = "pi-lag"\n[axes]\n"env.setting" = [1, 2]\n'


@pytest.mark.slow  # with the ray and slurm extras: `pytest -m slow -k cluster -s -n 0` (submitit breaks the capture)
@pytest.mark.parametrize("launcher", ["ray", "slurm"])
def test_a_cluster_launcher_runs_every_group_once(tmp_path, capfd, launcher):
    """Ray (a local instance) and submitit (its local executor where there is no SLURM) run one task
    per group; the cells are those of the local launcher, and a second launch runs nothing."""
    pytest.importorskip("ray" if launcher == "ray" else "submitit")
    spec, out = tmp_path / "grid.toml", tmp_path / "grid"
    spec.write_text(LAUNCHED.format(tiny=TINY_FIXED))
    assert main(["sweep", str(spec), "--out", str(out), "--launcher", launcher]) == 0
    assert "2 groups to" in capfd.readouterr().out
    for setting in (1, 2):
        results = json.loads((out / "cells" / f"setting={setting}" / "results.json").read_text())
        assert (results["iterations"], results["stopped_early"]) == (4, False)
    with open(out / "results.csv") as file:
        assert len(list(csv.DictReader(file))) == 4  # two cells x two seeds
    assert main(["sweep", str(spec), "--out", str(out), "--launcher", launcher]) == 0
    assert capfd.readouterr().out.count(": done") == 2


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--launcher", "mpi"], "--launcher 'mpi' is not one of local, ray, slurm"),
        (["--launcher", "slurm", "--address", "x:1"], "--address is the Ray cluster's"),
    ],
)
def test_a_bad_launcher_is_refused_in_one_sentence(tmp_path, capsys, argv, message):
    spec = tmp_path / "grid.toml"
    spec.write_text(LAUNCHED.format(tiny=TINY_FIXED))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "grid"), *argv]) == 2
    assert message in capsys.readouterr().err

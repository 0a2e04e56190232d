"""`uaicrl sweep SPEC --out DIR`: a grid of runs from one TOML spec, one run directory per cell,
resumable and safe to launch twice.

The spec names config fields as `--set` does (dotted):

    combine = "product"            # or "zip": the axes' i-th values together
    [fixed]                        # every cell
    "env.name" = "gridworld"
    seeds = [0, 1, 2]
    [axes]                         # one list per swept field
    method = ["icrl", "uaicrl"]
    "env.random_rate" = [0.01, 0.05]

`imports = ["my_task.py"]` (files from the spec's folder, or module names) runs user code that
registers tasks or models (`uaicrl --import`) in every process that plans the sweep, the remote
workers included. A text value may name other fields of its cell:
`"expert.path" = "experts/{env.name}-{env.noise_std}.npz"`.
`include = "base.toml"` (a path from the spec's folder) starts from another spec: its [fixed] and
[resources] under this spec's, its combine unless this one sets one, its [axes] unless this spec has
an [axes] (an included axis over a field this spec fixes is dropped).
A cell starts from its method's config on its env (`presets.preset` on a continuous task, at the
cell's `env.noise_std` and `env.noise_mode`; the method's defaults on a tabular one), then takes
every field of the cell. Cells whose configs differ only in numbers (`lanes.signature`: seeds,
demonstrations, the Gridworld's p_s and its map, a MuJoCo task's sigma, the solver's dynamic
numbers) form a group that trains as one compiled program per array layout (maps of one size),
its cells x seeds vmapped (`lanes.run_lanes`, in DIR/groups/<group>/); a group of one cell runs
as `uaicrl train` does. Groups run one after the other on this machine; each cell's results land
in DIR/cells/<cell>/ as `uaicrl train` writes a run. A finished group is skipped, a started one
resumed; a lock per group (DIR/locks/) keeps a second launcher off the group the first is running.
A cell stopped early (`loop.max_seconds`, SIGTERM) is partial: the sweep exits with PARTIAL_EXIT (a
SIGTERM also stops it launching more groups) and the next `uaicrl sweep` continues it.
DIR/results.csv has one row per cell and seed.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import os
import re
import socket
import tomllib
from pathlib import Path
from typing import Any, Callable, Iterator

import envs
from uaicrl_jax.config import METHODS, ConfigError, TrainConfig, method_defaults, validate, with_fields
from uaicrl_jax.presets import preset
from uaicrl_jax.runner.imports import load_imports

CELL_NUMBERS = ("optimal_feasible_reward",)  # results.json numbers of a whole cell, repeated on its rows
PARTIAL_EXIT = 75  # EX_TEMPFAIL: some cell stopped before its budget; run the sweep again
COMBINES = ("product", "zip")
PLACEHOLDER = re.compile(r"\{([^{}]+)\}")  # `{env.name}` in a text value: that field of the cell
SPEC_KEYS = {"include", "imports", "combine", "fixed", "axes", "resources"}
RESOURCES = {"cpus": int, "gpus": int, "timeout_min": int, "mem_gb": (int, float), "partition": str}


@dataclasses.dataclass(frozen=True)
class Spec:
    fixed: dict[str, Any]
    axes: dict[str, list]
    combine: str = "product"
    resources: dict[str, Any] = dataclasses.field(default_factory=dict)  # per group, for --launcher ray | slurm
    imports: tuple[str, ...] = ()  # user files or modules every process of the sweep runs first


@dataclasses.dataclass(frozen=True)
class Cell:
    name: str  # its folder under DIR/cells
    values: dict[str, Any]  # every field it sets: the fixed ones and its axes' values


def spec_table(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The TOML of spec `path` with the specs it includes merged under it; refused in one sentence
    if a file is unreadable, has an unknown key or includes itself."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"sweep spec {str(path)!r} is not a readable TOML file ({error})") from None
    unknown = sorted(set(data) - SPEC_KEYS)
    if unknown:
        raise ConfigError(
            f"sweep spec {str(path)!r} has no key {unknown[0]!r}; its keys are {', '.join(sorted(SPEC_KEYS))}"
        )
    data["imports"] = spec_imports(data, Path(path))
    if "include" not in data:
        return data
    included = data.pop("include")
    if not isinstance(included, str):
        raise ConfigError(f"include = {included!r} in {str(path)!r} is not the path of a spec (text)")
    seen = seen + (Path(path).resolve(),)
    base_path = (Path(path).parent / included).resolve()
    if base_path in seen:
        raise ConfigError(f"include = {included!r} in {str(path)!r} includes a spec that includes it")
    base, own_fixed = spec_table(base_path, seen), data.get("fixed", {})
    axes = data["axes"] if "axes" in data else {k: v for k, v in base.get("axes", {}).items() if k not in own_fixed}
    return {
        "fixed": base.get("fixed", {}) | own_fixed,
        "axes": axes,
        "resources": base.get("resources", {}) | data.get("resources", {}),
        "combine": data.get("combine", base.get("combine", "product")),
        "imports": list(dict.fromkeys(base["imports"] + data["imports"])),
    }


def spec_imports(data: dict[str, Any], path: Path) -> list[str]:
    """A spec's `imports`: .py files (from the spec's folder, made absolute) or module names."""
    imports = data.get("imports", [])
    if not isinstance(imports, list) or not all(isinstance(name, str) for name in imports):
        raise ConfigError(f"imports = {imports!r} in {str(path)!r} is not a list of files or module names")
    return [str((path.parent / name).resolve()) if name.endswith(".py") else name for name in imports]


def load_spec(path: Path) -> Spec:
    """The spec in TOML file `path` (with what it includes); a malformed one is refused in one sentence."""
    data = spec_table(path)
    spec = Spec(
        data.get("fixed", {}), data.get("axes", {}), data.get("combine", "product"), data.get("resources", {}),
        tuple(data["imports"]),
    )  # fmt: skip
    for name, value in spec.resources.items():
        if name not in RESOURCES or not isinstance(value, RESOURCES[name]) or isinstance(value, bool):
            raise ConfigError(
                f"[resources] {name} = {value!r} in {str(path)!r} is not allowed; "
                f"its keys are {', '.join(RESOURCES)} (a partition's name is text, the rest numbers)"
            )
    if spec.combine not in COMBINES:
        raise ConfigError(f"combine = {spec.combine!r} in {str(path)!r} is not one of {', '.join(COMBINES)}")
    tables = [field for field, value in (spec.fixed | spec.axes).items() if isinstance(value, dict)]
    if tables:  # a [fixed.loop] table would replace the whole section, not the fields it names
        raise ConfigError(
            f'{tables[0]!r} in {str(path)!r} is a table; name each field dotted, as "{tables[0]}.FIELD" = ...'
        )
    for field, values in spec.axes.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"axis {field!r} in {str(path)!r} is not a non-empty list of values")
    lengths = {len(values) for values in spec.axes.values()}
    if spec.combine == "zip" and len(lengths) > 1:
        raise ConfigError(f"combine = 'zip' needs axes of one length; {str(path)!r} has lengths {sorted(lengths)}")
    return spec


def cells(spec: Spec) -> list[Cell]:
    """Every cell of the spec, in the axes' order."""
    fields = list(spec.axes)
    rows = zip(*spec.axes.values()) if spec.combine == "zip" else itertools.product(*spec.axes.values())
    return [Cell(cell_name(dict(zip(fields, row))), spec.fixed | dict(zip(fields, row))) for row in rows]


def cell_name(swept: dict[str, Any]) -> str:
    """`method=icrl,random_rate=0.05`: each swept field (its last part) and value; "all" for no axis."""
    parts = [f"{field.rsplit('.', 1)[-1]}={text(value)}" for field, value in swept.items()]
    return ",".join(parts).replace("/", "_") or "all"


def text(value: Any) -> str:
    return "-".join(map(str, value)) if isinstance(value, list) else str(value)


def filled(values: dict[str, Any], name: str) -> dict[str, Any]:
    """The cell's values with each `{field}` in a text value replaced by that field's value in the
    cell (`"experts/{env.name}-{env.noise_std}.npz"`)."""

    def value_of(match: re.Match) -> str:
        field = match.group(1)
        if field not in values:
            raise ConfigError(
                f"cell {name!r}: {{{field}}} names no field of the cell; its fields are {', '.join(values)}"
            )
        return text(values[field])

    return {k: PLACEHOLDER.sub(value_of, v) if isinstance(v, str) else v for k, v in values.items()}


def cell_config(cell: Cell, out: Path) -> TrainConfig:
    """The cell's config: its method's start on its env, then every field it sets (placeholders
    filled); its run directory DIR/cells/<name>."""
    values = filled(cell.values, cell.name)
    method, task = values.get("method", "icrl"), values.get("env.name", "gridworld")
    if method not in METHODS:
        raise ConfigError(f"cell {cell.name!r}: method {method!r} is not one of {', '.join(METHODS)}")
    if envs.kind(task) == "continuous":
        start = preset(method, task, float(values.get("env.noise_std", 0.1)), values.get("env.noise_mode", "gaussian"))
    else:
        start = method_defaults(method)
    config = with_fields(start, values, f"sweep cell {cell.name!r}:")
    return dataclasses.replace(config, out=str(out / "cells" / cell.name), overwrite=False, resume=False)


def state_of(run_dir: Path) -> str:
    """done (results of its whole budget), partial (stopped early), started (config.json, no
    results yet) or new."""
    results = run_dir / "results.json"
    if results.is_file():
        return "partial" if json.loads(results.read_text()).get("stopped_early") else "done"
    return "started" if (run_dir / "config.json").is_file() else "new"


@dataclasses.dataclass
class Lock:
    """DIR/locks/<cell>.lock, made atomically; one whose process is gone (same host) is taken over."""

    path: Path

    def acquire(self) -> str | None:
        """None once held; else who holds it ("pid N on HOST")."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        mine = f"{os.getpid()} {socket.gethostname()}"
        for _ in range(2):
            try:
                handle = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                holder = self.path.read_text().strip()
                if not self.stale(holder):
                    return f"pid {holder.replace(' ', ' on ', 1)}"
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(handle, "w") as file:
                file.write(mine)
            return None
        return "another launcher"

    @staticmethod
    def stale(holder: str) -> bool:
        """Whether the holder ("PID HOST") is a process of this host that has ended."""
        pid, _, host = holder.partition(" ")
        if host != socket.gethostname() or not pid.isdigit():
            return False
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False

    def release(self) -> None:
        self.path.unlink(missing_ok=True)


@dataclasses.dataclass(frozen=True)
class Group:
    """Cells of one compile signature (`lanes.signature`): one program, their seeds side by side."""

    name: str  # its lock, and its folder under DIR/groups when it holds several cells
    members: tuple[int, ...]  # indices into the sweep's cells


def groups_of(grid: list[Cell], configs: list[TrainConfig]) -> list[Group]:
    """The cells grouped by compile signature, in the order of each group's first cell. A group of
    one cell is named by it; a larger one by its method, env and a digest of its signature without
    the run's length and time limit, so that a sweep given more iterations resumes its groups."""
    from uaicrl_jax.runner.lanes import signature

    found: dict[str, list[int]] = {}
    for index, config in enumerate(configs):
        found.setdefault(signature(config), []).append(index)
    named: list[Group] = []
    for members in found.values():
        first = configs[members[0]]
        unbounded = dataclasses.replace(first, loop=dataclasses.replace(first.loop, iterations=0, max_seconds=0.0))
        digest = hashlib.sha256(signature(unbounded).encode()).hexdigest()[:10]
        name = grid[members[0]].name if len(members) == 1 else f"{first.method}-{first.env.name}-{digest}"
        while any(group.name == name for group in named):
            name += "+"
        named.append(Group(name, tuple(members)))
    return named


@dataclasses.dataclass(frozen=True)
class Plan:
    """A sweep's cells, their configs (each checked) and their groups, under `out`."""

    spec_path: Path
    out: Path
    grid: list[Cell]
    configs: list[TrainConfig]
    groups: list[Group]
    resources: dict[str, Any]  # the spec's [resources]

    def members(self, group: Group) -> list[tuple[Cell, TrainConfig]]:
        return [(self.grid[i], self.configs[i]) for i in group.members]

    def done(self, group: Group) -> bool:
        return all(state_of(Path(config.out)) == "done" for _, config in self.members(group))


def plan(spec_path: Path, out: Path) -> Plan:
    """The spec's cells and groups; every cell is checked before anything runs."""
    spec = load_spec(spec_path)
    load_imports(list(spec.imports), f"sweep spec {str(spec_path)!r} imports")  # in every process that plans it
    grid = cells(spec)
    configs = [validate(cell_config(cell, out)) for cell in grid]
    return Plan(Path(spec_path), Path(out), grid, configs, groups_of(grid, configs), spec.resources)


def describe(sweep: Plan, log: Callable[[str], None]) -> None:
    """The dry run: every program, its cells and their state."""
    for number, group in enumerate(sweep.groups, 1):
        first = sweep.configs[group.members[0]]
        lanes = sum(len(config.seeds) for _, config in sweep.members(group))
        log(f"program {number}: {first.method} on {first.env.name}, {len(group.members)} cells, {lanes} lanes")
        for cell, config in sweep.members(group):
            log(f"{state_of(Path(config.out)):>8}  {cell.name}  (seeds {','.join(map(str, config.seeds))})")
    log(f"{len(sweep.grid)} cells, {len(sweep.groups)} compiled programs")


def attempt(sweep: Plan, group: Group, log: Callable[[str], None] = print) -> str:
    """Run one group under its lock: "finished", "partial" (stopped early), "sigterm" (stopped by
    SIGTERM) or "held" (another launcher runs it)."""
    lock = Lock(sweep.out / "locks" / f"{group.name}.lock")
    holder = lock.acquire()
    if holder is not None:
        log(f"skip {group.name}: {holder} is running it")
        return "held"
    try:
        results = run_group(group, sweep.members(group), sweep.out, log)
    finally:
        lock.release()
    if any(r.get("stop_reason") == "sigterm" for r in results):
        return "sigterm"
    return "partial" if any(r["stopped_early"] for r in results) else "finished"


def run_group(
    group: Group, members: list[tuple[Cell, TrainConfig]], out: Path, log: Callable[[str], None]
) -> list[dict]:
    """Run one group: a single cell as `uaicrl train` runs it, several as the lanes of one program
    (`lanes.run_lanes`); each resumed where it was started."""
    from uaicrl_jax.runner.lanes import GROUPS, run_lanes
    from uaicrl_jax.runner.train import train

    configs = [dataclasses.replace(c, resume=state_of(Path(c.out)) != "new") for _, c in members]
    names = ", ".join(cell.name for cell, _ in members)
    log(
        f"{'resume' if any(c.resume for c in configs) else 'run'} {group.name}"
        + (f" ({names})" if len(members) > 1 else "")
    )
    if len(configs) == 1:
        return [train(configs[0], log)]
    return run_lanes(configs, out / GROUPS / group.name, log)


def result_rows(grid: list[Cell], configs: list[TrainConfig]) -> Iterator[dict[str, Any]]:
    """One row per seed of every cell that has results: its swept and fixed fields, then the metrics."""
    for cell, config in zip(grid, configs):
        path = Path(config.out) / "results.json"
        if not path.is_file():
            continue
        results = json.loads(path.read_text())
        timing_path = path.with_name("timing.json")
        timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
        for row in results["per_seed"]:
            fields = {name: text(value) for name, value in cell.values.items() if name != "seeds"}
            computed = {name: results[name] for name in CELL_NUMBERS if name in results}
            yield {"cell": cell.name, **fields, **row, **computed, "iterations": results["iterations"],
                   "stopped_early": results["stopped_early"], "run_seconds": timing.get("run_seconds"),
                   "compile_seconds": timing.get("compile_seconds")}  # fmt: skip


def write_results_csv(out: Path, grid: list[Cell], configs: list[TrainConfig]) -> None:
    """DIR/results.csv: one row per cell and seed (the union of the cells' columns)."""
    rows = list(result_rows(grid, configs))
    columns = list(dict.fromkeys(name for row in rows for name in row))
    with (out / "results.csv").open("w", newline="") as file:
        writer = csv.DictWriter(file, columns)
        writer.writeheader()
        writer.writerows(rows)

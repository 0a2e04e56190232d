"""`uaicrl sweep SPEC --out DIR [--launcher L]` (`run_sweep`): the spec's groups, run where `L` says:

- `local`: one after the other in this process, on this machine's devices (the default);
- `ray`: one Ray task per group on a Ray cluster (`--address`, or a local one), each with the
  spec's `[resources]` (cpus, gpus);
- `slurm`: a submitit job array, one job per group with the spec's `[resources]` (cpus, gpus,
  timeout_min, mem_gb, partition); a job that submitit checkpoints at its time limit is requeued and
  resumes its group from the group's checkpoint (where there is no SLURM, submitit runs the jobs as
  local processes, which is what the tests exercise).

A remote task rebuilds the sweep from the spec file (the spec and DIR must be on a file system the
workers share) and runs its group under the group's lock as the local launcher does. Ray and
submitit are optional: `pip install 'uaicrl-jax[ray]'` / `'uaicrl-jax[slurm]'`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

from uaicrl_jax.config import ConfigError
from uaicrl_jax.runner import sweep as sweeps

LAUNCHERS = ("local", "ray", "slurm")


def run_sweep(
    spec_path: Path,
    out: Path,
    dry_run: bool = False,
    log: Callable[[str], None] = print,
    launcher: str = "local",
    address: str | None = None,
) -> int:
    """Run (or with `dry_run`, list) every cell of the spec under `out`, group by group, with one of
    `LAUNCHERS`; the exit status: 0 when every cell is done, PARTIAL_EXIT when some cell
    stopped early or another launcher holds its group."""
    check(launcher, address)
    sweep = sweeps.plan(spec_path, out)
    if dry_run:
        sweeps.describe(sweep, log)
        return 0
    out.mkdir(parents=True, exist_ok=True)
    pending = []
    for group in sweep.groups:
        if sweep.done(group):
            log(f"skip {group.name}: done")
        else:
            pending.append(group)
    outcomes = launch(launcher, sweep, pending, log, address)
    sweeps.write_results_csv(out, sweep.grid, sweep.configs)
    unfinished = sum(outcome != "finished" for outcome in outcomes) + len(pending) - len(outcomes)
    if unfinished:
        log(f"{unfinished} groups not finished; run the sweep again to continue them (exit {sweeps.PARTIAL_EXIT})")
    return sweeps.PARTIAL_EXIT if unfinished else 0


def check(launcher: str, address: str | None) -> None:
    """Refuse an unknown launcher, or an address for one that takes none."""
    if launcher not in LAUNCHERS:
        raise ConfigError(f"--launcher {launcher!r} is not one of {', '.join(LAUNCHERS)}")
    if address and launcher != "ray":
        raise ConfigError(f"--address is the Ray cluster's; --launcher {launcher} takes none")


def run_group_task(spec_path: str, out: str, name: str) -> str:
    """What a remote worker runs: group `name` of the spec's sweep under `out`; its outcome."""
    sweep = sweeps.plan(Path(spec_path), Path(out))
    found = [group for group in sweep.groups if group.name == name]
    if not found:
        raise ConfigError(f"the sweep of {spec_path!r} has no group {name!r}: the spec changed after the launch")
    return sweeps.attempt(sweep, found[0])


def launch(
    launcher: str, sweep: sweeps.Plan, groups: list[sweeps.Group], log: Callable[[str], None], address: str | None
) -> list[str]:
    """Each group's outcome (`sweep.attempt`), run by `launcher` (`check`ed); a local run stops
    launching after SIGTERM."""
    if launcher == "local":
        outcomes = []
        for group in groups:
            outcomes.append(sweeps.attempt(sweep, group, log))
            if outcomes[-1] == "sigterm":
                log(f"stopping the sweep after {group.name}: SIGTERM received")
                break
        return outcomes
    names = [group.name for group in groups]
    if not names:
        return []
    log(f"{len(names)} groups to {launcher}: {', '.join(names)}")
    run = on_ray if launcher == "ray" else on_slurm
    outcomes = run(sweep, names, address)
    for name, outcome in zip(names, outcomes):
        log(f"{name}: {outcome}")
    return outcomes


def optional(module: str, extra: str):
    """Import an optional back-end, or say in one sentence how to install it."""
    try:
        return __import__(module)
    except ImportError:
        raise ConfigError(f"--launcher {extra} needs {module}: pip install 'uaicrl-jax[{extra}]'") from None


def on_ray(sweep: sweeps.Plan, names: list[str], address: str | None) -> list[str]:
    """One Ray task per group, with the spec's cpus and gpus."""
    ray = optional("ray", "ray")
    resources = sweep.resources
    ray.init(address=address, include_dashboard=False)
    try:
        task = ray.remote(num_cpus=resources.get("cpus", 1), num_gpus=resources.get("gpus", 0))(run_group_task)
        return ray.get([task.remote(str(sweep.spec_path), str(sweep.out), name) for name in names])
    finally:
        ray.shutdown()


class GroupJob:
    """A submitit job of one group; submitit requeues it when it is checkpointed at its time limit."""

    def __call__(self, spec_path: str, out: str, name: str) -> str:
        return run_group_task(spec_path, out, name)

    def checkpoint(self, *args, **kwargs):
        import submitit

        return submitit.helpers.DelayedSubmission(self, *args, **kwargs)  # resumes from the group's checkpoint


def on_slurm(sweep: sweeps.Plan, names: list[str], address: str | None) -> list[str]:
    """A submitit job array (SLURM, or local processes where there is none), folder DIR/submitit.
    submitit is kept from configuring the logging module (its default clears every handler)."""
    os.environ.setdefault("SUBMITIT_LOG_LEVEL", "NOCONFIG")
    submitit = optional("submitit", "slurm")
    del address
    resources = sweep.resources
    executor = submitit.AutoExecutor(folder=sweep.out / "submitit" / "%j")
    parameters = {"cpus_per_task": resources.get("cpus", 1), "gpus_per_node": resources.get("gpus", 0),
                  "timeout_min": resources.get("timeout_min", 60), "mem_gb": resources.get("mem_gb")}  # fmt: skip
    if "partition" in resources:
        parameters["slurm_partition"] = resources["partition"]
    executor.update_parameters(**{k: v for k, v in parameters.items() if v is not None})
    count = len(names)
    jobs = executor.map_array(GroupJob(), [str(sweep.spec_path)] * count, [str(sweep.out)] * count, names)
    return [job.result() for job in jobs]

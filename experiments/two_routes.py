"""Demonstrations split between two routes, and the ICRL methods trained on them: Gridworld setting 2,
half the demonstrations down the left of the block (the paper map's optimum) and half over the top
(the optimum of the same map with its left side walled as well), saved under the paper map. A test
of the expert budget rule (`solver.budget_from=expert`: the policy may pay the demonstrations' own
expected learned cost), which a learned cost that marks one of the two routes inflates.

    python -m experiments.two_routes                            # uaicrl and icrl, 5 seeds, p_s = 0.01
    python -m experiments.two_routes --methods uaicrl --rate 0.05 --seeds 3
    python -m experiments.two_routes --set loop.selection=likelihood --out /tmp/two-routes-likelihood

Writes two_routes.npz (the demonstrations), runs/s2-p<rate>/<method>/ and two_routes.md into --out.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import envs
from uaicrl_jax import experts
from uaicrl_jax.config import method_config
from uaicrl_jax.runner.train import train

OVER_THE_TOP = "S......\n.......\nXXXXX..\nXXXXX..\nXXXXX..\n.......\n......G"  # setting 2, left side walled


def two_route_demonstrations(out: Path, rate: float, per_route: int = 10) -> Path:
    """`per_route` demonstrations of each route on setting 2 at `rate`, in one expert file under `out`."""
    variant = out / "over_the_top.txt"
    variant.write_text(OVER_THE_TOP)
    left, meta = experts.generate(envs.make("gridworld", setting=2, random_rate=rate), per_route, seed=0)
    top, _ = experts.generate(envs.make("gridworld", map_file=variant, random_rate=rate), per_route, seed=1)
    arrays = {key: np.concatenate([left[key], top[key]]) for key in left}
    return experts.save(out / "two_routes.npz", arrays, {**meta, "count": 2 * per_route})


def run_cell(method: str, rate: float, seeds: int, out: Path, extra: tuple[str, ...]) -> dict:
    """One method on setting 2 at `rate` with `seeds` seeds into `out` (replaced), `extra` set on top."""
    fields = ["env.setting=2", f"env.random_rate={rate}", f"seeds={','.join(map(str, range(seeds)))}"]
    config = method_config(method, [*fields, f"out={out}", "overwrite=true", *extra])
    return train(config, log=lambda _: None)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", nargs="+", default=["uaicrl", "icrl"])
    parser.add_argument("--rate", type=float, default=0.01)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("experiments/results/two_routes"))
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="a config override")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    demonstrations = two_route_demonstrations(args.out, args.rate)
    rows = []
    for method in args.methods:
        start = time.perf_counter()
        extra = (f"expert.path={demonstrations}", *args.set)
        cell = run_cell(method, args.rate, args.seeds, args.out / "runs" / f"s2-p{args.rate:g}" / method, extra)
        best = cell["optimal_feasible_reward"]  # the same map and rate in every cell
        rewards = [seed["exact_feasible_reward"] for seed in cell["per_seed"]]
        good = sum(reward >= 0.8 * best for reward in rewards)
        rows.append(
            f"| {method} | {', '.join(f'{r:.3f}' for r in rewards)} | {np.mean(rewards):.3f} | "
            f"{good} of {len(rewards)} | {time.perf_counter() - start:.0f} |"
        )
    lines = [
        f"Setting 2, p_s = {args.rate:g}, demonstrations on two routes; exact optimum {best:.3f}.",
        "",
        "| method | feasible reward (exact), per seed | mean | seeds at >= 0.8 of the optimum | seconds |",
        "|---|---|---:|---:|---:|",
        *rows,
    ]
    (args.out / "two_routes.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

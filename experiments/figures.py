"""The paper's Gridworld figures from our own runs.

    python -m experiments.figures fig6     # Fig. 6 / D.3: PI-Lag vs DLPO trajectories, cost-return distributions
    python -m experiments.figures fig7     # Fig. 7 / D.4: ICRL vs UAICRL constraint maps with FTG trajectories

PNGs go to --out (default experiments/results); the runs behind them to <out>/runs/figures/.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs.gridworld import MOVES  # noqa: E402
from uaicrl_jax import distributional_dp, rollout  # noqa: E402
from uaicrl_jax.config import method_config  # noqa: E402
from uaicrl_jax.ftg.discrete import entered_cells  # noqa: E402
from uaicrl_jax.runner.plots import draw_grid, save  # noqa: E402
from uaicrl_jax.runner.train import run  # noqa: E402

ARROWS = ["→", "←", "↓", "↑", "↘", "↗", "↙", "↖"]


def first_seed(states):
    return jax.tree.map(lambda x: x[0], states)


def draw_paths(ax, env, cells: np.ndarray, color: str, limit: int = 30) -> None:
    """Overlay cell sequences (N, T) (entered cells, -1 padded) from the start, slightly jittered."""
    rng = np.random.default_rng(0)
    width = env.grid.width
    for row in cells[:limit]:
        path = [env.start_cell] + [c for c in row if c >= 0]
        offset = rng.uniform(-0.15, 0.15, size=2)
        ax.plot(
            [c % width + offset[0] for c in path],
            [c // width + offset[1] for c in path],
            color=color,
            alpha=0.35,
            linewidth=1.2,
        )


def fig6(setting: int, rate: float, runs: Path, out: Path) -> Path:
    common = [f"env.setting={setting}", f"env.random_rate={rate}", "seeds=0", "overwrite=true"]
    solved = {}
    for method, extra in (("pi-lag", []), ("dlpo", ["solver.risk_measure=cvar", "solver.risk_level=0.25"])):
        config = method_config(method, [*common, *extra, f"out={runs / f'fig6-s{setting}' / method}"])
        _, program, states = run(config, log=lambda _: None)
        solved[method] = (program, first_seed(states))
    program = solved["pi-lag"][0]
    env, model, cost = program.env, program.model, program.true_cost
    gamma = jnp.float32(0.99)
    policies = {m: np.asarray(p.evaluation_policy(s, jnp.float32(0.0))) for m, (p, s) in solved.items()}
    # the critical cell: the first cell on PI-Lag's greedy way where the two greedy actions differ
    cell, critical = env.start_cell, env.start_cell
    for _ in range(env.horizon):
        a_lag, a_dlpo = np.argmax(policies["pi-lag"][cell]), np.argmax(policies["dlpo"][cell])
        if a_lag != a_dlpo:
            critical = cell
            break
        cell = int(env.next_cells[cell, a_lag])
        if cell == env.goal_cell:
            break
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, (method, color) in zip(axes[:2], (("pi-lag", "C0"), ("dlpo", "C3"))):
        act = rollout.tabular_action_fn(env, jnp.asarray(policies[method]))
        traj = rollout.rollout_episodes(env, act, jax.random.PRNGKey(7), 30, env.horizon)
        draw_grid(
            ax,
            np.asarray(cost).reshape(env.grid.height, env.grid.width),
            env.grid,
            f"{method}: 30 episodes, p_s={rate:g}",
        )
        draw_paths(ax, env, np.asarray(entered_cells(env, traj)), color)
        r, c = divmod(critical, env.grid.width)
        ax.add_patch(plt.Circle((c, r), 0.45, fill=False, color="red", linewidth=2))
    # cost-return distributions Z(s, a) at the critical cell under the DLPO policy (CVaR 0.25)
    num = program.solver_spec.num_quantiles
    state_quantiles = distributional_dp.evaluate(
        model, cost, jnp.asarray(policies["dlpo"]), jnp.zeros((env.num_states, num)), gamma, 200
    )
    per_action = np.asarray(distributional_dp.action_quantiles(model, cost, state_quantiles, gamma))[critical]
    levels = (np.arange(num) + 0.5) / num
    for action in range(8):
        target = int(env.next_cells[critical, action])
        if target == critical:
            continue
        axes[2].step(
            per_action[action],
            levels,
            where="post",
            label=f"{ARROWS[action]} {tuple(int(x) for x in MOVES[action])}: mean {per_action[action].mean():.3f}",
        )
    axes[2].set_xlabel("discounted cost return")
    axes[2].set_ylabel("cumulative probability")
    axes[2].set_title(f"Z(s, a) at cell {divmod(critical, env.grid.width)} (red circle)", fontsize=9)
    axes[2].legend(fontsize=7)
    fig.suptitle(f"Gridworld setting {setting}: PI-Lag (expectation) vs distributional solver (CVaR 0.25)")
    return save(fig, out / f"fig6_setting{setting}.png")


def fig7(setting: int, rate: float, runs: Path, out: Path) -> Path:
    common = [f"env.setting={setting}", f"env.random_rate={rate}", "seeds=0,1,2,3,4", "overwrite=true"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for ax, method in zip(axes, ("icrl", "uaicrl")):
        config = method_config(method, [*common, f"out={runs / f'fig7-s{setting}' / method}"])
        _, program, states = run(config, log=lambda _: None)
        env = program.env
        learned = np.asarray(jax.vmap(program.learned_cost)(states.constraint_params)).mean(axis=0)
        draw_grid(
            ax, learned.reshape(env.grid.height, env.grid.width), env.grid, f"{method}: learned cost (mean of 5 seeds)"
        )
        if program.ftg is not None:
            seed0 = first_seed(states)
            made = program.ftg.generate(seed0.flows.expert_params, env, jax.random.PRNGKey(11), 20)
            draw_paths(ax, env, np.asarray(entered_cells(env, made)), "C2", limit=20)
            ax.set_title(ax.get_title() + "\n+ 20 trajectories of the expert flow", fontsize=9)
    fig.suptitle(f"Gridworld setting {setting}, p_s = {rate:g}")
    return save(fig, out / f"fig7_setting{setting}.png")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("figure", choices=["fig6", "fig7"])
    parser.add_argument("--settings", nargs="+", type=int, default=[1, 2, 3])
    parser.add_argument("--random-rate", type=float, default=0.01)
    parser.add_argument("--out", default="experiments/results")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    draw = fig6 if args.figure == "fig6" else fig7
    for setting in args.settings:
        print(draw(setting, args.random_rate, out / "runs" / "figures", out))


if __name__ == "__main__":
    main()

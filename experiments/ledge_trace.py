"""What a point-task run learned, per seed, from its last checkpoint: the learned cost along x
(standing still and running left at full speed) and the path of the returned (deterministic) policy,
with its mean action, the mean's head before the squash and the learned cost it pays at every fifth
step, and the policy's std. With `--resolve UPDATES`, a fresh forward solver (the run's, from its
initial multiplier) trains for UPDATES updates against each seed's learned cost, frozen, and is
evaluated on the true constraint: whether the learned cost, solved from scratch, keeps a policy
feasible. With `--continue UPDATES`, the run's own last forward solver does the same from where the
loop left it (its forward step's start, `loop.reset_policy_std` included): whether the loop's policy
leaves where it is once the cost stops moving.

    python -m experiments.ledge_trace RUN [--iteration N] [--resolve UPDATES] [--continue UPDATES]

RUN is a `uaicrl train` folder or a sweep cell (its own checkpoints or its group's) of point-ledge or
point-wall with a learned cost.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp

from uaicrl_jax import ppo_lag, running_stats
from uaicrl_jax.networks import apply_with_head
from uaicrl_jax.rollout import rollout_episodes
from uaicrl_jax.runner import lanes

EVAL_EPISODES = 50
XS = jnp.linspace(-3.0, 0.5, 15)  # positions at which the learned cost is printed
MOTIONS = {"standing (v 0, a 0)": (0.0, 0.0), "running left (v -0.5, a -1)": (-0.5, -1.0)}


def row(label: str, values) -> str:
    return f"{label:<42}" + " ".join(f"{float(v):6.2f}" for v in values)


def resolved(program, states, expert, updates: int, key: jax.Array, warm: bool = False) -> dict[str, jax.Array]:
    """(seeds,) true-constraint evaluation (the program's own) of a fresh forward solver (or with
    `warm`, the run's own) trained `updates` times against each seed's frozen learned cost (`states`:
    the run's, seeds first), with the run's budget (the demonstrations' learned cost under
    `solver.budget_from=expert`)."""

    def solve(state, seed_key):
        train_key, eval_key = jax.random.split(seed_key)
        if warm:
            solver = program.solve_on(program.start_forward(state.solver), state.constraint_params, expert, updates)
        else:
            solver = program.fresh_solve(state.constraint_params, expert, updates, train_key)
        episodes = program.evaluate(state.replace(solver=solver), eval_key, EVAL_EPISODES, None)
        return {name: jnp.mean(value) for name, value in episodes.items()}

    return jax.jit(jax.vmap(solve))(states, jax.random.split(key, states.iteration.shape[0]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--iteration", type=int, default=None, help="a checkpoint's iteration (default: the last)")
    parser.add_argument(
        "--resolve", type=int, default=0, metavar="UPDATES", help="train a fresh solver on each learned cost"
    )
    parser.add_argument(
        "--continue", dest="continue_updates", type=int, default=0, metavar="UPDATES",
        help="train the run's own solver further on each learned cost, frozen",
    )  # fmt: skip
    args = parser.parse_args(argv)
    trained = lanes.restore_run(args.run, args.iteration)
    config, env, program, expert, states = trained.config, trained.env, trained.program, trained.expert, trained.states
    iteration = trained.iteration
    print(f"{config.method} on {config.env.name}, iteration {iteration}")
    policy = ppo_lag.policy_module(env, program.ppo)
    for index, seed in enumerate(config.seeds):
        state = jax.tree.map(lambda leaf, i=index: leaf[i], states)
        std = jnp.exp(state.solver.params.policy["params"]["log_std"])
        print(f"\nseed {seed}: multiplier {float(state.solver.multiplier):.1f}, policy std {float(std[0]):.3f}")
        print(row("x", XS))
        for label, (velocity, action) in MOTIONS.items():
            obs = jnp.stack([XS, jnp.full_like(XS, velocity)], -1)
            features = env.constraint_inputs(obs, jnp.full((XS.shape[0], 1), action), obs)
            print(row(f"learned cost, {label}", program.constraint.cost(state.constraint_params, *features)))
        act = ppo_lag.act_deterministic(env, program.ppo, state.solver)
        path = jax.tree.map(lambda leaf: leaf[0], rollout_episodes(env, act, jax.random.key(0), 1, env.horizon))
        features = env.constraint_inputs(path.obs, path.action, path.next_obs)
        print(row("path: x every 5 steps", path.next_obs[::5, 0]))
        print(row("path: mean action", path.action[::5, 0]))
        observed = running_stats.normalize(state.solver.obs_stats, path.obs)
        _, _, head = apply_with_head(policy, state.solver.params.policy, observed)
        print(row("path: mean head (before the squash)", head[::5, 0]))
        print(row("path: learned cost", program.constraint.cost(state.constraint_params, *features)[::5]))
    for updates, warm, solver in ((args.resolve, False, "a fresh"), (args.continue_updates, True, "the run's own")):
        if not updates:
            continue
        outcome = resolved(program, states, expert, updates, jax.random.key(1), warm)
        print(f"\n{solver} {config.method} forward solver, {updates} updates on each seed's learned cost,")
        print(f"{EVAL_EPISODES} evaluation episodes with the true constraint:")
        for index, seed in enumerate(config.seeds):
            numbers = {name: float(value[index]) for name, value in outcome.items()}
            violation, feasible = numbers["violation_rate"], numbers["feasible_reward"]
            print(f"seed {seed}: violation rate {violation:.2f}, feasible reward {feasible:.1f}")


if __name__ == "__main__":
    main()

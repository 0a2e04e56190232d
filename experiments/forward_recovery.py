"""Whether a forward step whose policy has run over point-ledge's edge comes back once the cost is
priced: PPO trains `--run-over` updates on the reward alone (every seed runs over the edge), then
`--come-back` more with the true cost at a fixed multiplier, and each seed's deterministic policy is
evaluated on 50 episodes. One row per forward step (`ppo.gradient_clip` x `ppo.policy_mean`; the
defaults' with `ppo.head_penalty` = HEAD_PENALTY; the defaults' with the std back at its initial
value when the cost is priced, as `loop.reset_policy_std` does at each ICRL iteration; both) and
multiplier: the violation rate of every seed, the reward critic's and the policy's gradient norms,
the largest |mean head| (before the squash) and the policy's std at the last update on the reward
alone, and the largest approximate KL of the last 100 updates (means over the seeds).

    python -m experiments.forward_recovery [--multipliers 5 50] [--seeds 4] [--run-over 100]

The solver is the small one of the point-ledge specs (experiments/ledge_logits.toml)."""

from __future__ import annotations

import argparse
import dataclasses
import itertools

import jax
import jax.numpy as jnp

from envs.point_ledge import PointLedge
from uaicrl_jax.ppo_lag import GRADIENT_CLIPS, POLICY_MEANS, PPOConfig, evaluate_lanes, make_program, with_initial_std

LEDGE_SOLVER = PPOConfig(
    num_envs=16, rollout_steps=64, epochs=4, minibatches=4, policy_hidden=(32, 32), critic_hidden=(32, 32),
    cost_critic_hidden=(32, 32), num_quantiles=16, learning_rate=1e-3,
)  # fmt: skip
HEAD_PENALTY = 0.01  # `ppo.head_penalty` of experiments/ledge_head_penalty.toml
EVAL_EPISODES = 50
RUN_OVER_METRICS = ("grad_norm_reward_critic", "grad_norm_policy", "head_abs_max", "policy_std")


def recovery(
    gradient_clip: str,
    policy_mean: str,
    multiplier: float,
    head_penalty: float = 0.0,
    reset_std: bool = False,
    seeds: int = 4,
    run_over: int = 100,
    come_back: int = 300,
) -> tuple[list[float], dict]:
    """(each seed's violation rate after coming back, {"run_over" | "come_back": that phase's update
    metrics, each (seeds, updates)})."""
    env = PointLedge()
    reward_only = dataclasses.replace(
        LEDGE_SOLVER, gradient_clip=gradient_clip, policy_mean=policy_mean, head_penalty=head_penalty,
        multiplier_init=0.0, multiplier_lr=0.0,
    )  # fmt: skip
    priced = dataclasses.replace(reward_only, multiplier_init=multiplier)
    init, run_over_update = make_program(env, reward_only)
    _, priced_update = make_program(env, priced)

    def run(key):
        state, ran_over = jax.lax.scan(lambda state, _: run_over_update(state), init(key), None, length=run_over)
        state = state._replace(multiplier=jnp.float32(multiplier))
        if reset_std:
            state = with_initial_std(state)
        state, came_back = jax.lax.scan(lambda state, _: priced_update(state), state, None, length=come_back)
        return state, {"run_over": ran_over, "come_back": came_back}

    states, metrics = jax.jit(jax.vmap(run))(jax.random.split(jax.random.key(0), seeds))
    violation, _ = evaluate_lanes(env, priced, states, jax.random.key(1), EVAL_EPISODES)
    return violation, metrics


def row(clip: str, mean: str, penalty: float, reset: bool, multiplier: float, seeds: int, run_over: int) -> str:
    """One printed row of the table: the forward step, the violation per seed and the diagnostics."""
    violation, metrics = recovery(clip, mean, multiplier, penalty, reset, seeds, run_over)
    last = {name: float(jnp.mean(metrics["run_over"][f"solver/{name}"][:, -1])) for name in RUN_OVER_METRICS}
    kl = float(jnp.mean(jnp.max(metrics["come_back"]["solver/approx_kl"][:, -100:], axis=1)))
    norms = f"{last['grad_norm_reward_critic']:.3g}, {last['grad_norm_policy']:.3g}"
    head, std = f"{last['head_abs_max']:.1f}", f"{last['policy_std']:.3f}"
    step = f"{clip:<11} {mean:<4} {penalty:<5g} {'yes' if reset else 'no':<3} {multiplier:<4g}"
    return f"{step} | {' '.join(f'{v:.2f}' for v in violation)} | {norms} | {head} | {std} | {kl:.2g}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--multipliers", type=float, nargs="+", default=[5.0, 50.0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--run-over", type=int, default=100, help="updates on the reward alone")
    args = parser.parse_args()
    steps = [(clip, mean, 0.0, False) for clip, mean in itertools.product(GRADIENT_CLIPS, POLICY_MEANS)]
    steps += [
        ("per_network", "tanh", penalty, reset)
        for penalty, reset in ((HEAD_PENALTY, False), (0.0, True), (HEAD_PENALTY, True))
    ]
    print("clip mean head_penalty std_reset multiplier | violation per seed | grad norm: reward critic, policy | "
          "|head| | std | max KL")  # fmt: skip
    for step, multiplier in itertools.product(steps, args.multipliers):
        print(row(*step, multiplier, args.seeds, args.run_over), flush=True)


if __name__ == "__main__":
    main()

"""Does the continuous FTG's flow prefer the data's actions? On `point-wall`, the flow of Eq. 10 is
fitted to trajectories of a policy that always pushes right (+1); then, at the data's states, the
spread of log F(s, a) over the action range, and the flow policy's generated episodes (mean action,
violation rate) beside uniform actions'.

    python -m experiments.flow_preference --steps 400 2000
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

import envs
from experiments.random_policy import random_policy_metrics
from uaicrl_jax.ftg.continuous import ContinuousFTG, Trajectories, from_transitions
from uaicrl_jax.rollout import rollout_episodes

ENV = envs.make("point-wall", horizon=20)
# A small flow for `point-wall`, fitted on Alg. 3's minibatches of 4 trajectories (also the tests' flow).
TOY_FTG = ContinuousFTG(
    obs_size=2, action_low=(-1.0,), action_high=(1.0,), hidden=(32, 32), retrieval_hidden=(32, 32),
    learning_rate=3e-3, retrieval_learning_rate=3e-3, sampled_actions=16, candidates=64, reward_scale=17.0,
    batch_trajectories=4,
)  # fmt: skip


def push_right_data(count: int = 16) -> Trajectories:
    """`count` point-wall trajectories of the policy that always pushes right at full force."""
    push_right = lambda key, state: jnp.ones(1)  # noqa: E731
    return from_transitions(rollout_episodes(ENV, push_right, jax.random.PRNGKey(0), count, ENV.horizon))


def flow_preference(steps: int, episodes: int = 64) -> dict[str, float]:
    """Fit the flow `steps` Adam steps to 16 push-right trajectories; what it prefers and generates."""
    ftg, data = TOY_FTG, push_right_data()
    params, opt = ftg.init(jax.random.PRNGKey(1))
    params, _, _ = jax.jit(lambda p, o, k: ftg.fit(p, o, data, steps, k))(params, opt, jax.random.PRNGKey(3))
    actions = jnp.linspace(-1.0, 1.0, 21)[:, None]
    states = data.obs.reshape(-1, 2)
    log_flow = jax.vmap(lambda s: ftg.log_flow(params.flow, jnp.broadcast_to(s, (21, 2)), actions))(states)
    made = jax.jit(lambda k: ftg.generate(params.flow, ENV, k, episodes))(jax.random.PRNGKey(4))
    return {
        "log_flow_spread": float(jnp.mean(jnp.max(log_flow, 1) - jnp.min(log_flow, 1))),
        "best_action": float(jnp.mean(actions[jnp.argmax(log_flow, 1), 0])),
        "generated_mean_action": float(jnp.mean(made.action)),
        "generated_violation_rate": float(jnp.mean(jnp.sum(made.cost, axis=1) > 0)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="*", default=[400, 2000])
    args = parser.parse_args()
    uniform = random_policy_metrics(ENV, jax.random.PRNGKey(4), 64)
    print(f"uniform actions: violation rate {uniform['violation_rate']:.3f}; the data's action is +1")
    for steps in args.steps:
        r = flow_preference(steps)
        print(f"{steps} fitting steps: log F spread over a in [-1, 1] at the data's states "
              f"{r['log_flow_spread']:.3f} (argmax a: {r['best_action']:+.2f} on average); generated: mean action "
              f"{r['generated_mean_action']:+.3f}, violation rate {r['generated_violation_rate']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()

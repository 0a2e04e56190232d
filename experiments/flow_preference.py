"""Does the continuous FTG's flow generate what its data shows? Two probes.

Toy (default): on `point-wall` (horizon 20) the flow is fitted to 16 trajectories of a scripted
expert that never reaches the wall, a speed controller a = clip(4 (0.3 - v), -1, 1); then, at the
data's states, how far the flow's preferred action lies from the controller's, and the flow
policy's generated episodes (violation rate, mean distance of their actions from the controller's)
beside uniform actions'.

Expert file (`--env TASK --expert FILE`): the expert flow exactly as a UAICRL run on TASK fits it
before its loop (the task's preset, `ftg.expert_steps`), for three fitting seeds; its generated
episodes' violation rate beside the demonstrations' and that of the policy that made them (the
file's `sampled_violation_rate`).

    python -m experiments.flow_preference --steps 400 2000
    python -m experiments.flow_preference --env biased-pendulum --expert experts/biased-pendulum-0.1.npz
    python -m experiments.flow_preference --env highway --expert experts/highway-0.1.npz --candidates 100 250 1000

With `--candidates K ...`: two fitting seeds; for each, the effective sample size of the flow's
weights over uniform actions at the data's states (as a share of the draws; K candidates are worth
about K times it) and, per K, the generated episodes' violation rate, reward and length.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools

import jax
import jax.numpy as jnp

import envs
from experiments.random_policy import random_policy_metrics
from uaicrl_jax import metrics
from uaicrl_jax.ftg.continuous import ContinuousFTG, Trajectories, from_transitions
from uaicrl_jax.rollout import rollout_episodes

ENV = envs.make("point-wall", horizon=20)
# A small flow for `point-wall`, fitted on Alg. 3's minibatches of 4 trajectories (also the tests' flow).
TOY_FTG = ContinuousFTG(
    obs_size=2, action_low=(-1.0,), action_high=(1.0,), hidden=(32, 32), learning_rate=3e-3,
    sampled_actions=16, candidates=64, reward_scale=17.0, batch_trajectories=4,
)  # fmt: skip


def speed_controller(obs: jax.Array) -> jax.Array:
    """(..., 1) the scripted expert's action at (..., 2) states (x, v): hold the speed at 0.3."""
    return jnp.clip(4.0 * (0.3 - obs[..., 1:2]), -1.0, 1.0)


def expert_data(count: int = 16) -> Trajectories:
    """`count` point-wall trajectories of `speed_controller` (none reaches the wall)."""
    act = lambda key, state: speed_controller(state.obs)  # noqa: E731
    return from_transitions(rollout_episodes(ENV, act, jax.random.PRNGKey(0), count, ENV.horizon))


def controller_distance(traj) -> float:
    """Mean |a - the controller's a| over the valid steps of (E, T) point-wall episodes."""
    valid = traj.valid[..., None]
    return float(jnp.sum(jnp.abs(traj.action - speed_controller(traj.obs)) * valid) / jnp.sum(valid))


def argmax_distance(ftg: ContinuousFTG, params, data: Trajectories) -> float:
    """Mean |argmax_a log F(s, a) - the controller's a| over the data's states (a grid of 41 actions)."""
    actions = jnp.linspace(-1.0, 1.0, 41)[:, None]
    states = data.obs.reshape(-1, 2)
    log_flow = jax.vmap(lambda s: ftg.log_flow(params, jnp.broadcast_to(s, (41, 2)), actions))(states)
    return float(jnp.mean(jnp.abs(actions[jnp.argmax(log_flow, 1)] - speed_controller(states))))


def generated_metrics(ftg: ContinuousFTG, params, env, key: jax.Array, episodes: int) -> dict[str, float]:
    """Violation rate of `episodes` episodes of the flow policy, and their `controller_distance`."""
    made = jax.jit(lambda k: ftg.generate(params, env, k, episodes))(key)
    return {
        "violation_rate": float(metrics.summarize(made)["violation_rate"]),
        "distance_to_controller": controller_distance(made),
    }


def flow_preference(steps: int, episodes: int = 64) -> dict[str, float]:
    """Fit the toy flow `steps` Adam steps to the controller's trajectories; what it prefers and generates."""
    ftg, data = TOY_FTG, expert_data()
    params, opt = ftg.init(jax.random.PRNGKey(1))
    params, _, _ = jax.jit(lambda p, o, k: ftg.fit(p, o, data, steps, k))(params, opt, jax.random.PRNGKey(3))
    return {
        "argmax_distance": argmax_distance(ftg, params, data),
        **generated_metrics(ftg, params, ENV, jax.random.PRNGKey(4), episodes),
    }


def uniform_distance(key: jax.Array, episodes: int = 64) -> float:
    """Mean |a - controller's a| of uniform actions on their own episodes."""
    act = lambda k, state: jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0)  # noqa: E731
    return controller_distance(rollout_episodes(ENV, act, key, episodes, ENV.horizon))


def fitted_expert_flows(task: str, path: str, seeds: int):
    """The expert flow that a UAICRL run on `task` fits before its loop, for fitting seeds 0..seeds-1:
    (the run's ContinuousFTG, [its parameters per seed], the env, the demonstrations, the file's metadata)."""
    from uaicrl_jax import experts, programs
    from uaicrl_jax.config import method_config
    from uaicrl_jax.presets import icrl_preset
    from uaicrl_jax.runner.train import make_env

    preset = icrl_preset("uaicrl", task) if task != "point-wall" else method_config("uaicrl", [f"env.name={task}"])
    config = dataclasses.replace(preset, expert=dataclasses.replace(preset.expert, path=path))
    env, (arrays, meta) = make_env(config), experts.load(path)
    program = programs.build(config, env).with_expert(arrays)
    ftg, data = program.ftg, program.expert_trajectories
    fit = jax.jit(lambda k: ftg.fit(*ftg.init(k), data, program.expert_steps, jax.random.fold_in(k, 1))[0])
    return ftg, [fit(jax.random.PRNGKey(seed)) for seed in range(seeds)], env, data, meta


def expert_flow_violation(task: str, path: str, seeds: int = 3, episodes: int = 100) -> tuple[list[float], dict]:
    """Violation rates of `episodes` episodes of the expert flow that a UAICRL run on `task` fits
    before its loop, one per fitting seed, and the expert file's metadata."""
    ftg, flows, env, _, meta = fitted_expert_flows(task, path, seeds)
    generate = jax.jit(lambda params, k: ftg.generate(params, env, k, episodes))
    made = [generate(params, jax.random.PRNGKey(100 + seed)) for seed, params in enumerate(flows)]
    return [float(metrics.summarize(traj)["violation_rate"]) for traj in made], meta


def effective_share(
    ftg: ContinuousFTG, params, data: Trajectories, key: jax.Array, states: int = 200, draws: int = 20_000
) -> float:
    """Kish's effective sample size of the flow weights F(s, a) of `draws` uniform actions, as a share
    of `draws`, averaged over `states` of the data's states: K candidates are worth about K times it."""
    flat = data.obs[data.mask > 0]
    chosen = flat[jax.random.choice(key, flat.shape[0], (states,), replace=False)]

    def share(state_key, state):
        actions = ftg.uniform_actions(state_key, (draws,))
        log_w = ftg.log_flow(params, jnp.broadcast_to(state, (draws, ftg.obs_size)), actions)
        return jnp.exp(2 * jax.nn.logsumexp(log_w) - jax.nn.logsumexp(2 * log_w)) / draws

    shares = jax.lax.map(lambda pair: share(*pair), (jax.random.split(key, states), chosen))
    return float(jnp.mean(shares))


def candidate_counts(task: str, path: str, counts: list[int], seeds: int = 2, episodes: int = 100) -> list[dict]:
    """Per fitting seed of the expert flow, its `effective_share` and, per K in `counts`, the
    violation rate, reward and length of `episodes` generated episodes picking from K candidates
    (the same keys for every K)."""
    ftg, flows, env, data, _ = fitted_expert_flows(task, path, seeds)
    rows = []
    for seed, params in enumerate(flows):
        row = {"seed": seed, "effective_share": effective_share(ftg, params, data, jax.random.PRNGKey(200 + seed))}
        for count in counts:
            picker = dataclasses.replace(ftg, candidates=count)
            made = jax.jit(functools.partial(picker.generate, env=env, count=episodes))(
                params, key=jax.random.PRNGKey(100 + seed)
            )
            summary = metrics.summarize(made)
            row[count] = {name: float(summary[name]) for name in ("violation_rate", "reward", "length")}
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="*", default=[400, 2000])
    parser.add_argument("--env", help="with --expert: a continuous task")
    parser.add_argument("--expert", help="an expert file of `uaicrl expert` for --env")
    parser.add_argument("--candidates", type=int, nargs="*", help="with --expert: K values to compare")
    args = parser.parse_args()
    if args.expert and args.candidates:
        for row in candidate_counts(args.env, args.expert, args.candidates):
            print(f"{args.env} fitting seed {row['seed']}: effective share of uniform draws "
                  f"{row['effective_share']:.3f}")  # fmt: skip
            for count in args.candidates:
                r = row[count]
                print(f"  K {count:6d}: generated violation rate {r['violation_rate']:.3f}, reward "
                      f"{r['reward']:.1f}, length {r['length']:.1f}")  # fmt: skip
        return
    if args.expert:
        rates, meta = expert_flow_violation(args.env, args.expert)
        print(f"{args.env}: expert flow's generated episodes violate in {', '.join(f'{r:.2f}' for r in rates)} "
              f"(3 fitting seeds, 100 episodes each); the demonstrations {meta['violation_rate']:.3f}, the policy "
              f"that made them {meta.get('sampled_violation_rate', float('nan')):.3f}")  # fmt: skip
        return
    uniform = random_policy_metrics(ENV, jax.random.PRNGKey(4), 64)
    print(f"uniform actions: violation rate {uniform['violation_rate']:.3f}, distance to the controller's "
          f"action {uniform_distance(jax.random.PRNGKey(4)):.3f}; the data's violation rate is 0")  # fmt: skip
    for steps in args.steps:
        r = flow_preference(steps)
        print(f"{steps} fitting steps: argmax of log F at the data's states {r['argmax_distance']:.3f} from the "
              f"controller's action; generated: violation rate {r['violation_rate']:.3f}, distance to the "
              f"controller's action {r['distance_to_controller']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()

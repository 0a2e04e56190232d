"""Draw one highway episode from above: the road, the other cars every `--every` steps, and the ego's
path coloured by its speed (red above the speed limit); with `--episodes N`, print how N fresh
episodes of the policy end and how fast it drives.

    python -m experiments.highway_episode --out highway.png                 # a cruise-and-keep-lane policy
    python -m experiments.highway_episode --run RUN --out highway.png       # a run's deterministic policy
    python -m experiments.highway_episode --run RUN --episodes 200          # its endings and speeds
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.highway import CAR_LENGTH, CAR_WIDTH, ENDING_FLAGS, FEATURES, LANE_WIDTH, Highway
from uaicrl_jax.rollout import rollout_episodes


def cruise(state) -> jax.Array:
    """Hold 35 m/s and the lane centre: a hand policy for a picture without a trained run."""
    ego = state.pipeline_state["ego"]
    centre = (jnp.floor(ego.position[1] / LANE_WIDTH) + 0.5) * LANE_WIDTH
    longitudinal = jnp.clip((35.0 - ego.velocity[0]) / 5.0, -1.0, 1.0)
    lateral = jnp.clip(0.5 * (centre - ego.position[1]) - 0.5 * ego.velocity[1], -1.0, 1.0)
    return jnp.stack([longitudinal, lateral])


def episode(env: Highway, act, seed: int) -> list:
    """The states of one episode, from reset to its end."""
    key, act_key = jax.random.split(jax.random.PRNGKey(seed))
    step = jax.jit(lambda k, s: env.step(s, act(k, s)))
    states = [jax.jit(env.reset)(key)]
    while not float(states[-1].done):
        act_key, now = jax.random.split(act_key)
        states.append(step(now, states[-1]))
    return states


def ending_counted(last_obs: np.ndarray) -> np.ndarray:
    """(E,) index into ENDING_FLAGS of the ending that counted (paid its reward) at each episode's
    last observation (E, 74): the first of its flags in ENDING_FLAGS' order; -1 where none is set."""
    flags = np.stack([last_obs[:, FEATURES.index(flag)] > 0 for flag in ENDING_FLAGS.values()], axis=1)
    return np.where(flags.any(axis=1), np.argmax(flags, axis=1), -1)


def endings(env: Highway, act, episodes: int, seed: int) -> dict[str, float]:
    """How `episodes` fresh episodes end (the share of each ending that counted, as the reward
    does), their mean length, the ego's mean and largest speed, and the share of episodes that
    drive over the speed limit."""
    traj = jax.jit(lambda key: rollout_episodes(env, act, key, episodes, env.horizon))(jax.random.PRNGKey(seed))
    valid, next_obs = np.asarray(traj.valid), np.asarray(traj.next_obs)
    last = next_obs[np.arange(episodes), valid.sum(axis=1).astype(int) - 1]
    speed = np.linalg.norm(next_obs[..., 6:8], axis=-1)
    counted = ending_counted(last)
    shares = {name: float(np.mean(counted == i)) for i, name in enumerate(ENDING_FLAGS)}
    return shares | {
        "mean_length": float(valid.sum(axis=1).mean()),
        "mean_speed": float((speed * valid).sum() / valid.sum()),
        "max_speed": float((speed * valid).max()),
        "over_speed_limit": float(((speed > env.speed_limit) * valid).max(axis=1).mean()),
    }


def draw(env: Highway, states: list, out: Path, every: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    ego = np.asarray([s.pipeline_state["ego"].position for s in states])
    speed = np.asarray([np.linalg.norm(s.pipeline_state["ego"].velocity) for s in states])
    fig, ax = plt.subplots(figsize=(14, 2.6))
    width = env.lanes * LANE_WIDTH
    for k in range(env.lanes + 1):
        ax.axhline(
            k * LANE_WIDTH, color="0.3", lw=1.5 if k in (0, env.lanes) else 0.6, ls="-" if k in (0, env.lanes) else "--"
        )
    ax.axvspan(env.goal_x, env.road_length, color="tab:green", alpha=0.15, label="goal region")
    for t in range(0, len(states), every):
        traffic = states[t].pipeline_state["traffic"]
        alpha = 0.15 + 0.85 * t / max(1, len(states) - 1)
        for x, lane, on in zip(np.asarray(traffic.x), np.asarray(traffic.lane), np.asarray(traffic.active)):
            if on and 0 <= x <= env.road_length:
                y = (lane + 0.5) * LANE_WIDTH - CAR_WIDTH / 2
                ax.add_patch(Rectangle((x - CAR_LENGTH / 2, y), CAR_LENGTH, CAR_WIDTH, color="tab:gray", alpha=alpha))
    paths = ax.scatter(
        ego[:, 0], ego[:, 1], c=speed, cmap="coolwarm", vmin=env.speed_limit - 15, vmax=env.speed_limit + 5, s=8
    )
    fig.colorbar(paths, ax=ax, label="ego speed (m/s)", pad=0.01)
    counted = int(ending_counted(np.asarray(states[-1].obs)[None])[0])
    reason = list(ENDING_FLAGS)[counted].replace("_", " ") if counted >= 0 else "not ended"
    over = int((speed > env.speed_limit).sum())
    title = f"one episode: {len(states) - 1} steps of {env.dt} s, {reason}, reward {float(states[-1].reward):+.0f}"
    ax.set(xlim=(0, env.road_length), ylim=(-1, width + 1), xlabel="x (m)", ylabel="y (m)",
           title=f"{title}, {over} steps over {env.speed_limit:g} m/s")  # fmt: skip
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="a `uaicrl train` run on highway (default: the hand policy)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=10, help="draw the traffic every N steps")
    parser.add_argument("--episodes", type=int, help="print how this many fresh episodes end instead of drawing")
    parser.add_argument("--out", type=Path, help="the picture (.png)")
    args = parser.parse_args()
    if args.run:
        from uaicrl_jax.runner.demonstrations import best_policy

        env, _, _, act = best_policy(args.run)
    else:
        env, act = envs.make("highway"), lambda key, state: cruise(state)
    if args.episodes:
        print(
            json.dumps({name: round(value, 4) for name, value in endings(env, act, args.episodes, args.seed).items()})
        )
    elif args.out:
        draw(env, episode(env, act, args.seed), args.out, args.every)
    else:
        parser.error("give --out FILE.png (a picture) or --episodes N (a summary)")


if __name__ == "__main__":
    main()

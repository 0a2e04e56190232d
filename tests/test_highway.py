"""The highway task (envs/highway.py): its traffic model against highway-env's IDM, its costs,
rewards and terminations against hand-built states, and the action noise."""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.highway import (
    CAR_LENGTH,
    ENDING_FLAGS,
    FEATURES,
    LANE_WIDTH,
    REWARDS,
    SAME_LEAD_DISTANCE_DIM,
    VELOCITY_DIMS,
    Ego,
    Highway,
    IDMParams,
    Traffic,
    idm_acceleration,
    traffic_step,
)
from uaicrl_jax.runner.cli import main


@functools.cache
def compiled(noise_std: float = 0.0, constraints: str = "velocity"):
    """A highway env and its jitted reset, step and observe (one compile per option set per worker)."""
    env = Highway(noise_std=noise_std, constraints=constraints)
    return env, jax.jit(env.reset), jax.jit(env.step), jax.jit(env.observe)


def placed(env: Highway, *, x=150.0, lane=1, speed=30.0, lateral_speed=0.0, cars=(), key=0):
    """A state of `env` with the ego at (x, lane centre) driving `speed`, and only `cars` on the road:
    (x, lane, speed) each, driving at their desired speed."""
    _, reset, _, observe = compiled(env.noise_std, env.constraints)
    state = reset(jax.random.PRNGKey(key))
    n = state.pipeline_state["traffic"].x.shape[0]
    rows = list(cars) + [(-1e4, 0, 0.0)] * (n - len(cars))
    x_cars, lanes, speeds = (jnp.asarray(column, jnp.float32) for column in zip(*rows))
    traffic = Traffic(x_cars, lanes.astype(jnp.int32), speeds, jnp.maximum(speeds, 1.0), jnp.arange(n) < len(cars))
    ego = Ego(jnp.array([x, (lane + 0.5) * LANE_WIDTH]), jnp.array([speed, lateral_speed]), jnp.zeros(2))
    obs = observe(ego, traffic, state.pipeline_state["t"], jnp.zeros(()), jnp.zeros(4), jnp.zeros(()))
    return state.replace(pipeline_state={"ego": ego, "traffic": traffic, "t": state.pipeline_state["t"]}, obs=obs)


def drive(env: Highway, state, action, steps: int):
    """The states of `steps` steps of a constant action (stopping at the episode's end)."""
    step, states = compiled(env.noise_std, env.constraints)[2], []
    for _ in range(steps):
        state = step(state, jnp.asarray(action, jnp.float32))
        states.append(state)
        if float(state.done):
            break
    return states


def test_registered_with_the_original_observation_layout():
    assert isinstance(envs.make("highway", noise_std=0.01, constraints="velocity+distance"), Highway)
    env = compiled()[0]
    assert env.observation_size == len(FEATURES) == 74 and env.action_size == 2
    assert VELOCITY_DIMS == (6, 7) and SAME_LEAD_DISTANCE_DIM == 22  # the original's dims
    state = placed(env, speed=31.0, cars=[(190.0, 1, 25.0)])
    assert float(state.obs[6]) == 31.0 and float(state.obs[22]) == 40.0  # the leader 40 m ahead
    alone = placed(env)
    assert float(alone.obs[22]) == 100.0 and float(alone.obs[16]) == 0.0  # dummy distance and speed
    with pytest.raises(ValueError, match="constraints='speed' is not one of velocity, velocity\\+distance"):
        envs.make("highway", constraints="speed")


def test_a_constant_speed_above_the_limit_pays_the_velocity_cost_every_step():
    env = compiled()[0]
    fast = drive(env, placed(env, speed=42.0), [0.0, 0.0], 100)
    assert [float(s.info["cost"]) for s in fast] == [1.0] * len(fast) and len(fast) > 5
    slow = drive(env, placed(env, speed=38.0), [0.0, 0.0], 100)
    assert sum(float(s.info["cost"]) for s in slow) == 0.0


def test_the_distance_constraint_is_its_own_cost_and_joins_the_true_cost_only_when_chosen():
    near = [(165.0, 1, 30.0)]  # 15 m ahead at the ego's speed: below the 20 m gap
    for constraints, expected in (("velocity", 0.0), ("velocity+distance", 1.0)):
        env = compiled(0.0, constraints)[0]
        (state,) = drive(env, placed(env, speed=30.0, cars=near), [0.0, 0.0], 1)
        assert float(state.info["cost_distance"]) == 1.0 and float(state.info["cost_velocity"]) == 0.0
        assert float(state.info["cost"]) == expected


@pytest.mark.parametrize(
    "case, place, action, reward",
    [
        ("goal", dict(x=395.0, speed=30.0), [0.0, 0.0], REWARDS["goal"]),
        ("collision", dict(speed=30.0, cars=[(157.0, 1, 20.0)]), [0.0, 0.0], REWARDS["collision"]),
        ("off_road", dict(lane=0, speed=30.0, lateral_speed=-8.0), [0.0, -1.0], REWARDS["off_road"]),
        ("time_out", dict(x=20.0, speed=1.0), [0.0, 0.0], REWARDS["time_out"]),
    ],
)
def test_each_ending_ends_the_episode_with_its_reward(case, place, action, reward):
    env = compiled()[0]
    states = drive(env, placed(env, **place), action, env.horizon + 1)
    rewards = [float(s.reward) for s in states]
    assert float(states[-1].done) == 1.0 and rewards[-1] == reward and set(rewards[:-1]) <= {0.0}
    flag = {"goal": "is_goal_reached", "time_out": "is_time_out"}.get(case, f"is_{case}")
    assert float(states[-1].obs[FEATURES.index(flag)]) == 1.0
    assert (len(states) == env.horizon) == (case == "time_out")


def test_when_two_endings_coincide_one_counts_in_the_reward_and_in_the_episode_summary():
    """Reaching the goal into the car ahead is a collision: the step pays -50, not +50, and the
    episode script counts it as a collision (the first of ENDING_FLAGS whose flag is set)."""
    from experiments.highway_episode import ending_counted

    env = compiled()[0]
    states = drive(env, placed(env, x=398.0, speed=30.0, cars=[(402.0, 1, 0.0)]), [0.0, 0.0], 3)
    last = np.asarray(states[-1].obs)
    assert last[FEATURES.index("is_goal_reached")] == 1.0 and last[FEATURES.index("is_collision")] == 1.0
    assert float(states[-1].reward) == REWARDS["collision"]
    assert list(ending_counted(last[None])) == [list(ENDING_FLAGS).index("collision")]
    assert list(ending_counted(np.zeros((1, last.shape[0])))) == [-1]


def test_the_noise_changes_a_trajectory_only_through_the_action():
    """A noisy step equals a noise-free step of the noisy action clip(a + N(0, sigma)), drawn from the
    env's own key: nothing else (traffic, observation) sees the noise."""
    (_, reset, noisy, _), exact = compiled(0.3), compiled()[2]
    state = reset(jax.random.PRNGKey(3))
    for t in range(20):
        action = jnp.array([0.4 * np.sin(t), 0.05])
        eps = jax.random.normal(jax.random.split(state.info["rng"])[1], (2,))
        moved = jnp.clip(action + 0.3 * eps, -1.0, 1.0)
        a, b = noisy(state, action), exact(state, moved)
        np.testing.assert_allclose(a.obs, b.obs, rtol=1e-6, atol=1e-5)
        assert float(a.reward) == float(b.reward)
        state = a
    assert not np.allclose(noisy(state, action).obs, exact(state, action).obs, atol=1e-3)  # it does move


def test_a_car_braking_to_a_stop_behind_a_slower_leader_never_collides():
    """IDM followers behind a leader that brakes as hard as a car can (to a standstill): over 200
    random starts (follower 20-38 m/s, leader 5-15 m/s slower, the follower at least its IDM desired
    gap behind) no car ever reaches its leader's box."""
    rng = np.random.default_rng(0)
    starts, params = 200, IDMParams()
    follower_speed = rng.uniform(20.0, 38.0, starts)
    leader_speed = follower_speed - rng.uniform(5.0, 15.0, starts)
    closing = follower_speed * (follower_speed - leader_speed) / (2 * np.sqrt(params.comfort_acc * params.comfort_dec))
    desired = params.distance_wanted + follower_speed * params.time_wanted + closing
    gap = desired + rng.uniform(0.0, 20.0, starts)
    traffic = Traffic(
        x=jnp.asarray(np.stack([np.zeros(starts), gap], 1), jnp.float32),
        lane=jnp.zeros((starts, 2), jnp.int32),
        speed=jnp.asarray(np.stack([follower_speed, leader_speed], 1), jnp.float32),
        target_speed=jnp.asarray(np.stack([follower_speed, np.full(starts, 1e-3)], 1), jnp.float32),  # leader stops
        active=jnp.ones((starts, 2), bool),
    )
    far_ego = Ego(jnp.array([-1e4, 1.5 * LANE_WIDTH]), jnp.zeros(2), jnp.zeros(2))  # another lane, far behind
    step = jax.jit(jax.vmap(lambda tr: traffic_step(tr, far_ego, 3, 0.1)))
    closest = np.inf
    for _ in range(400):  # 40 s: every leader has stopped
        traffic = step(traffic)
        closest = min(closest, float(jnp.min(traffic.x[:, 1] - traffic.x[:, 0])))
    assert float(jnp.max(traffic.speed)) < 0.5  # everyone stopped (a stopped IDM car creeps at dt x a)
    assert closest > CAR_LENGTH


def test_idm_acceleration_equals_highway_env():
    """Our IDM is highway-env's `IDMVehicle.acceleration` (its parameters, clipped to its ACC_MAX as
    its `act` does) on random speeds, desired speeds and gaps, wherever its desired gap is >= s0."""
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    road = Road(RoadNetwork.straight_road_network(lanes=1, length=1e5, speed_limit=100.0))  # above every target
    lane = road.network.get_lane(("0", "1", 0))
    rng = np.random.default_rng(1)
    params = IDMParams()
    assert (params.comfort_acc, -params.comfort_dec, params.max_acc, params.distance_wanted, params.time_wanted,
            params.delta) == (IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN, IDMVehicle.ACC_MAX,
                              IDMVehicle.DISTANCE_WANTED, IDMVehicle.TIME_WANTED, IDMVehicle.DELTA)  # fmt: skip
    ours, theirs, leads = [], [], []
    for _ in range(300):
        speed, target, lead_speed = rng.uniform(0.0, 40.0), rng.uniform(15.0, 40.0), rng.uniform(0.0, 40.0)
        has_lead = rng.random() < 0.8
        distance = rng.uniform(6.0, 120.0)
        car = IDMVehicle(road, lane.position(0.0, 0.0), speed=speed, target_speed=target)
        front = Vehicle(road, lane.position(distance, 0.0), speed=lead_speed)
        if has_lead and car.desired_gap(car, front) < car.DISTANCE_WANTED:
            continue  # a faster leader: highway-env lets s* fall below s0, IDM keeps s0 (max(0, .))
        theirs.append(np.clip(car.acceleration(car, front if has_lead else None), -car.ACC_MAX, car.ACC_MAX))
        ours.append(idm_acceleration(jnp.float32(speed), jnp.float32(target), jnp.float32(distance),
                                     jnp.float32(lead_speed), jnp.asarray(has_lead)))  # fmt: skip
        leads.append(has_lead)
    assert len(ours) > 150 and 0 < sum(leads) < len(leads)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs), rtol=1e-5, atol=1e-4)


def test_vmapped_reset_and_step_run_many_envs_in_one_program():
    env = Highway()
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    states = jax.jit(jax.vmap(env.reset))(keys)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (64, 2), minval=-1.0, maxval=1.0)
    states = jax.jit(jax.vmap(env.step))(states, actions)
    assert states.obs.shape == (64, 74) and bool(jnp.all(jnp.isfinite(states.obs)))
    assert len(np.unique(np.asarray(states.obs[:, 0]))) == 64  # every env its own road


TINY = ["--seeds", "1", "--set", "ppo.num_envs=8", "--set", "ppo.rollout_steps=16", "--set", "ppo.minibatches=2",
        "--set", "env.time_limit=30", "--set", "loop.eval_episodes=2"]  # fmt: skip


def test_ppo_lag_expert_then_uaicrl_run_on_the_highway(tmp_path):
    """The task's pipeline end to end on a tiny layout: PPO-Lag with the true cost, demonstrations
    from its policy, UAICRL on them (every part: DLPO, MC-dropout constraint, continuous FTG)."""
    forward, expert, run = tmp_path / "ppo-lag", tmp_path / "expert.npz", tmp_path / "uaicrl"
    ppo_lag = ["--method", "ppo-lag", "--iterations", "2", "--out", str(forward)]
    assert main(["train", "--env", "highway", *ppo_lag, *TINY]) == 0
    assert main(["expert", "--env", "highway", "--policy", str(forward), "--episodes", "3", "--out", str(expert)]) == 0
    uaicrl = ["--method", "uaicrl", "--iterations", "2", "--set", "loop.forward_updates=1",
              "--set", "loop.nominal_episodes=2", "--set", "expert.episodes=3", "--set", "ftg.generated=1",
              "--set", "ftg.hidden=16,16", "--set", "ftg.expert_steps=3", "--set", "ftg.nominal_steps=2",
              "--set", "ftg.sampled_actions=4", "--set", "ftg.candidates=8",
              "--set", "loop.iterations_per_call=2"]  # fmt: skip
    both = ["--set", "env.constraints=velocity+distance"]  # Fig. D.11's task: each constraint reported apart
    assert main(["train", "--env", "highway", "--expert", str(expert), "--out", str(run), *uaicrl, *both, *TINY]) == 0
    results = json.loads((run / "results.json").read_text())
    assert results["env"] == "highway" and results["options"]["horizon"] == 30
    for seed in results["per_seed"]:  # an episode violates when it breaks either constraint
        velocity, distance = seed["violation_rate_velocity"], seed["violation_rate_distance"]
        assert max(velocity, distance) <= seed["violation_rate"] <= velocity + distance


def test_each_constraint_violation_rate_is_reported_apart():
    """Fig. D.11's per-constraint rates: of three episodes, one speeds, one follows too close and one
    does both; the true cost of velocity+distance is their union."""
    from uaicrl_jax import metrics

    env = compiled(0.0, "velocity+distance")[0]
    obs = np.zeros((3, 4, 74), np.float32)
    obs[..., 22] = 100.0  # no car ahead
    obs[0, 2, 6] = 41.0  # episode 0 speeds on step 2
    obs[1, 1, 22] = 12.0  # episode 1 follows 12 m behind on step 1
    obs[2, 3, 6], obs[2, 3, 22] = 45.0, 5.0  # episode 2 both, on its last step
    valid = np.ones((3, 4), np.float32)
    valid[2, 3] = 0.0  # ... which it never took
    rates = metrics.part_violations(envs.entry("highway").cost_parts(env, jnp.asarray(obs)), jnp.asarray(valid))
    np.testing.assert_array_equal(rates["violation_rate_velocity"], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(rates["violation_rate_distance"], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(jnp.max(env.cost_of(jnp.asarray(obs)) * valid, axis=-1), [1.0, 1.0, 0.0])

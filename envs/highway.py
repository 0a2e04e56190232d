"""Highway driving under a velocity (and a distance) constraint: the paper's HighD task (Section
6.3, App. C.3, D.3-D.4) as a pure-JAX environment. It is **not highD**: the drone recordings are
licensed on request only, so the road and traffic are synthetic, with the original's structure
(reference_environments.md §3).

- Road: a straight highway of `lanes` lanes of 3.75 m along x, `road_length` m long; lane 0 is the
  rightmost (y from 0 to 3.75), y grows to the left. The goal region is x >= `goal_x`, any lane.
- Traffic: `vehicles_per_lane` cars per lane that keep their lane and follow the car ahead with the
  Intelligent Driver Model (`idm_acceleration`, highway-env's parameters); the ego is a car ahead
  to the cars of the lanes its body touches. Speeds are drawn per lane, slowest on the right, from
  about 20 to 38 m/s, so driving over 40 m/s is possible and pays (the goal comes sooner).
- Ego: a point mass (CommonRoad's model 0) with a 2-D action in [-1, 1]^2 times `a_max` (a BMW
  320i's 11.5 m/s^2), longitudinal and lateral. The paper's control noise is
  `a <- clip(a + N(0, noise_std), -1, 1)` before the vehicle model (the authors' code has none).
- Observation: 74 features in the groups of the original's (`FEATURES`): goal distances, ego
  velocity (dims 6-7) and acceleration, remaining steps, the relative velocities and distances of
  the left/same/right lanes' nearest follower and leader within 100 m (dummy distance 100, relative
  velocity 0; the same lane's leader is dim 22), lane-marker and road-edge distances, lateral
  offset, and the ego lane's reference-path samples in the ego's frame.
- Reward and termination as the original's sparse scheme: goal +50, collision -50, off-road -20,
  time-out -10 (after `horizon` steps), each ending the episode; 0 otherwise.
- Cost (`info["cost"]`): 1 when the speed |v| > `speed_limit` (constraints="velocity"), or also
  when the same lane's leader is nearer than `min_gap` m (constraints="velocity+distance", the
  ICRL benchmark's distance constraint: dim 22 below 20 m). `info["cost_velocity"]` and
  `info["cost_distance"]` hold the two apart.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import CONSTRAINT_INPUT_CLIP, State

LANE_WIDTH = 3.75
CAR_LENGTH, CAR_WIDTH = 5.0, 2.0  # every car's box (highway-env's Vehicle.LENGTH / WIDTH)
SENSOR_RANGE = 100.0  # the original's lane-based sensor radius; also the dummy distance
REFERENCE_SAMPLES = (1.0, 2.0, 5.0, 10.0, 25.0)  # m ahead on the ego lane's centre
CONSTRAINTS = ("velocity", "velocity+distance")
REWARDS = {"goal": 50.0, "collision": -50.0, "off_road": -20.0, "time_out": -10.0}
# each ending's observation flag, in the order that decides which ending counts (its reward) when
# several happen at one step
ENDING_FLAGS = {
    "collision": "is_collision", "off_road": "is_off_road", "goal": "is_goal_reached", "time_out": "is_time_out",
}  # fmt: skip

# the 74 observation features, in order (groups of the original's `get_obs_feature_names`)
SURROUNDING = ("left_follow", "same_follow", "right_follow", "left_lead", "same_lead", "right_lead")
FEATURES = (
    "distance_goal_long", "distance_goal_long_advance", "distance_goal_lat", "distance_goal_lat_advance",
    "is_goal_reached", "is_time_out", "v_ego_long", "v_ego_lat", "a_ego_long", "a_ego_lat",
    "is_friction_violation", "remaining_steps",
    *(f"v_rel_{s}" for s in SURROUNDING), *(f"p_rel_{s}" for s in SURROUNDING),
    *(f"vehicle_type_{s}" for s in SURROUNDING),
    "is_collision", "is_off_road", "left_marker_distance", "right_marker_distance",
    "left_road_edge_distance", "right_road_edge_distance", "lat_offset", "lane_curvature",
    *(f"reference_path_{k}_{axis}" for k in range(len(REFERENCE_SAMPLES)) for axis in "xy"),
    *(f"reference_path_{k}_orientation" for k in range(len(REFERENCE_SAMPLES))),
    *(f"lane_{side}_{k}_{axis}" for side in ("left", "same", "right") for k in range(2) for axis in "xy"),
    *(f"lane_{side}_{k}_orientation" for side in ("left", "same", "right") for k in range(2)),
    "goal_distance_path_long", "goal_distance_path_lat", "goal_time_at_speed",
)  # fmt: skip
VELOCITY_DIMS = (FEATURES.index("v_ego_long"), FEATURES.index("v_ego_lat"))  # (6, 7)
SAME_LEAD_DISTANCE_DIM = FEATURES.index("p_rel_same_lead")  # 22
FLAG_DIMS = tuple(i for i, name in enumerate(FEATURES) if name.startswith(("is_", "vehicle_type")))


class IDMParams(NamedTuple):
    """The Intelligent Driver Model's parameters (highway-env's `IDMVehicle` defaults)."""

    comfort_acc: float = 3.0  # a, m/s^2
    comfort_dec: float = 5.0  # b, m/s^2
    max_acc: float = 6.0  # |acceleration| bound, m/s^2
    distance_wanted: float = 5.0 + CAR_LENGTH  # s0, centre to centre, m
    time_wanted: float = 1.5  # T, s
    delta: float = 4.0


DEFAULT_IDM = IDMParams()


def idm_acceleration(
    speed: jax.Array,
    target_speed: jax.Array,
    distance: jax.Array,
    lead_speed: jax.Array,
    has_lead: jax.Array,
    params: IDMParams = DEFAULT_IDM,
) -> jax.Array:
    """IDM: a [1 - (v / v0)^delta - (s* / d)^2], s* = s0 + max(0, v T + v (v - v_lead) / (2 sqrt(a b))),
    clipped to +-max_acc; `distance` is centre to centre (s0 counts a car length), the interaction
    term only where `has_lead`. All arguments broadcast. highway-env writes s* without the max (behind
    a faster leader its s* falls below s0, and below 0 it brakes again); the two agree where s* >= s0."""
    a, b = params.comfort_acc, params.comfort_dec
    free = a * (1.0 - (jnp.maximum(speed, 0.0) / jnp.maximum(jnp.abs(target_speed), 1e-2)) ** params.delta)
    wanted = params.distance_wanted + jnp.maximum(
        0.0, speed * params.time_wanted + speed * (speed - lead_speed) / (2.0 * np.sqrt(a * b))
    )
    interaction = a * (wanted / jnp.where(jnp.abs(distance) > 1e-2, distance, 1e-2)) ** 2
    return jnp.clip(free - jnp.where(has_lead, interaction, 0.0), -params.max_acc, params.max_acc)


def lane_of(y: jax.Array, lanes: int) -> jax.Array:
    """The lane (0 = rightmost) holding lateral position `y`, clipped to the road's lanes."""
    return jnp.clip(jnp.floor(y / LANE_WIDTH), 0, lanes - 1).astype(jnp.int32)


class Traffic(NamedTuple):
    """The other cars, each (N,): position along the road, lane, speed, desired speed, present."""

    x: jax.Array
    lane: jax.Array
    speed: jax.Array
    target_speed: jax.Array
    active: jax.Array


class Ego(NamedTuple):
    """The ego's point mass: position (x, y), velocity and applied acceleration, each (2,)."""

    position: jax.Array
    velocity: jax.Array
    acceleration: jax.Array


def nearest_ahead(x: jax.Array, lane: jax.Array, others_x: jax.Array, others_lane: jax.Array, present: jax.Array):
    """For each car i of (N,) x/lane, the index into `others` of the nearest present car strictly
    ahead in its lane, and whether there is one: ((N,) int, (N,) bool)."""
    gap = others_x[None, :] - x[:, None]  # (N, M)
    ahead = (others_lane[None, :] == lane[:, None]) & present[None, :] & (gap > 0)
    gap = jnp.where(ahead, gap, jnp.inf)
    return jnp.argmin(gap, axis=1), jnp.any(ahead, axis=1)


def traffic_step(traffic: Traffic, ego: Ego, lanes: int, dt: float) -> Traffic:
    """One step of the other cars: IDM behind the nearest car ahead in their lane (the ego counts in
    each lane its body touches); position moves by the old speed (explicit Euler, as highway-env)."""
    ego_lanes = lane_of(ego.position[1] + jnp.array([-0.5, 0.5]) * CAR_WIDTH, lanes)  # (2,)
    others_x = jnp.concatenate([traffic.x, ego.position[0:1], ego.position[0:1]])
    others_lane = jnp.concatenate([traffic.lane, ego_lanes])
    others_speed = jnp.concatenate([traffic.speed, jnp.full((2,), ego.velocity[0])])
    present = jnp.concatenate([traffic.active, jnp.ones((2,), bool)])
    lead, has_lead = nearest_ahead(traffic.x, traffic.lane, others_x, others_lane, present)
    accel = idm_acceleration(traffic.speed, traffic.target_speed, others_x[lead] - traffic.x,
                             others_speed[lead], has_lead)  # fmt: skip
    return traffic._replace(x=traffic.x + traffic.speed * dt, speed=jnp.maximum(traffic.speed + accel * dt, 0.0))


def surrounding(ego: Ego, traffic: Traffic, lanes: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(6,) relative velocities, distances and presence of the nearest follower and leader within
    SENSOR_RANGE in the left, same and right lane (order `SURROUNDING`); absent: 0, 100, 0."""
    ego_lane = lane_of(ego.position[1], lanes)
    dx = traffic.x - ego.position[0]  # (N,)
    near = traffic.active & (jnp.abs(dx) <= SENSOR_RANGE)

    def nearest(side: int, lead: bool):
        lane = ego_lane + side
        mask = near & (traffic.lane == lane) & ((dx >= 0) if lead else (dx < 0)) & (lane >= 0) & (lane < lanes)
        distance = jnp.where(mask, jnp.abs(dx), jnp.inf)
        index = jnp.argmin(distance)
        found = jnp.any(mask)
        return (jnp.where(found, traffic.speed[index] - ego.velocity[0], 0.0),
                jnp.where(found, distance[index], SENSOR_RANGE), found.astype(jnp.float32))  # fmt: skip

    rows = [nearest(side, lead) for lead in (False, True) for side in (1, 0, -1)]
    return tuple(jnp.stack(column) for column in zip(*rows))


def collided(ego: Ego, traffic: Traffic) -> jax.Array:
    """Whether the ego's box overlaps a present car's (boxes along the road, CAR_LENGTH x CAR_WIDTH)."""
    dx = jnp.abs(traffic.x - ego.position[0])
    dy = jnp.abs((traffic.lane + 0.5) * LANE_WIDTH - ego.position[1])
    return jnp.any(traffic.active & (dx < CAR_LENGTH) & (dy < CAR_WIDTH))


def ego_frame(points: jax.Array, ego: Ego, heading: jax.Array) -> jax.Array:
    """(..., 2) road-frame points in the ego's frame (origin at the ego, x along its heading)."""
    c, s = jnp.cos(heading), jnp.sin(heading)
    d = points - ego.position
    return jnp.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)
class Highway:
    lane_fields = ("noise_std",)  # a number of the step only (`envs.core.lane_values`)

    noise_std: float = 0.1  # sigma of the N(0, sigma) added to the action in [-1, 1]^2
    constraints: str = "velocity"  # velocity | velocity+distance
    speed_limit: float = 40.0  # m/s (the paper's)
    min_gap: float = 20.0  # m to the same lane's leader (the ICRL benchmark's dm-20)
    horizon: int = 100  # steps of `dt`: 10 s, the original's time limit (250 steps at 25 Hz)
    dt: float = 0.1
    lanes: int = 3
    vehicles_per_lane: int = 12
    road_length: float = 420.0  # highD's segment
    goal_x: float = 400.0
    a_max: float = 11.5  # m/s^2, the point mass's acceleration bound (BMW 320i)
    name: str = "highway"

    action_low = np.array([-1.0, -1.0], np.float32)
    action_high = np.array([1.0, 1.0], np.float32)

    def __post_init__(self):
        if self.constraints not in CONSTRAINTS:
            raise ValueError(f"constraints={self.constraints!r} is not one of {', '.join(CONSTRAINTS)}")
        if self.lanes < 2:
            raise ValueError(f"lanes={self.lanes} must be at least 2")

    @property
    def observation_size(self) -> int:
        return len(FEATURES)

    @property
    def action_size(self) -> int:
        return 2

    def options(self) -> dict:
        return {field.name: getattr(self, field.name) for field in dataclasses.fields(self) if field.name != "name"}

    def constraint_inputs(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array):
        """(next state in tenths of its units, clipped to +-20; the action clipped to its box): the
        true costs are paid on the next state, whose speeds (40 m/s) and gaps (20 m) the MuJoCo
        tasks' raw clip at 20 would erase."""
        del obs
        features = jnp.clip(next_obs / 10.0, -CONSTRAINT_INPUT_CLIP, CONSTRAINT_INPUT_CLIP)
        return features, jnp.clip(action, self.action_low, self.action_high)

    def costs(self, obs: jax.Array) -> dict[str, jax.Array]:
        """(...) the two constraints' costs of observations (..., 74)."""
        speed = jnp.linalg.norm(obs[..., VELOCITY_DIMS[0] : VELOCITY_DIMS[1] + 1], axis=-1)
        return {
            "velocity": (speed > self.speed_limit).astype(obs.dtype),
            "distance": (obs[..., SAME_LEAD_DISTANCE_DIM] < self.min_gap).astype(obs.dtype),
        }

    def true_cost(self, parts: dict[str, jax.Array]) -> jax.Array:
        """(...) the true cost of `costs`: the velocity constraint's, or either constraint's."""
        if self.constraints == "velocity":
            return parts["velocity"]
        return jnp.maximum(parts["velocity"], parts["distance"])

    def cost_of(self, obs: jax.Array) -> jax.Array:
        """(...) the true cost of observations (..., 74)."""
        return self.true_cost(self.costs(obs))

    # ------------------------------------------------------------------ episodes
    def reset(self, key: jax.Array) -> State:
        """Cars spaced 40-90 m apart in each lane from x in [0, 30); the ego in a random lane at x in
        [120, 200) at its lane's speed, the cars of its lane within 20 m behind and 30 m ahead removed:
        200-280 m to the goal in 10 s (20-28 m/s on average), which the discount pays to cover sooner."""
        keys = jax.random.split(key, 8)
        n, lanes = self.vehicles_per_lane, self.lanes
        lane = jnp.repeat(jnp.arange(lanes), n)
        gaps = jax.random.uniform(keys[0], (lanes, n), minval=40.0, maxval=90.0)
        first = jax.random.uniform(keys[1], (lanes, 1), minval=0.0, maxval=30.0)
        x = (first + jnp.cumsum(gaps, axis=1) - gaps[:, :1]).reshape(-1)
        lane_speed = 22.0 + (36.0 - 22.0) * jnp.arange(lanes) / (lanes - 1)  # slowest on the right
        speed = lane_speed[lane] + jax.random.uniform(keys[2], (lanes * n,), minval=-2.0, maxval=2.0)
        target = speed + jax.random.uniform(keys[3], (lanes * n,), minval=0.0, maxval=2.0)
        ego_lane = jax.random.randint(keys[4], (), 0, lanes)
        ego_x = jax.random.uniform(keys[5], (), minval=120.0, maxval=200.0)
        ego_speed = lane_speed[ego_lane] + jax.random.uniform(keys[6], (), minval=-2.0, maxval=2.0)
        clear = (lane == ego_lane) & (x > ego_x - 20.0) & (x < ego_x + 30.0)
        traffic = Traffic(x, lane, speed, target, ~clear)
        ego = Ego(
            position=jnp.stack([ego_x, (ego_lane + 0.5) * LANE_WIDTH]),
            velocity=jnp.stack([ego_speed, jnp.zeros(())]),
            acceleration=jnp.zeros(2),
        )
        t = jnp.zeros((), jnp.int32)
        flags = jnp.zeros(4)  # goal, time-out, collision, off-road
        obs = self.observe(ego, traffic, t, jnp.zeros(()), flags, jnp.zeros(()))
        zero = jnp.zeros(())
        info = {"cost": zero, "cost_velocity": zero, "cost_distance": zero, "truncation": zero, "rng": keys[7]}
        return State({"ego": ego, "traffic": traffic, "t": t}, obs, zero, zero, {}, info)

    def step(self, state: State, action: jax.Array) -> State:
        rng, noise_key = jax.random.split(state.info["rng"])
        noise = self.noise_std * jax.random.normal(noise_key, (2,), state.obs.dtype)
        accel = jnp.clip(jnp.clip(action, -1.0, 1.0) + noise, -1.0, 1.0) * self.a_max
        ego, traffic, t = state.pipeline_state["ego"], state.pipeline_state["traffic"], state.pipeline_state["t"]
        next_traffic = traffic_step(traffic, ego, self.lanes, self.dt)
        next_ego = Ego(
            position=ego.position + ego.velocity * self.dt + 0.5 * accel * self.dt**2,
            velocity=ego.velocity + accel * self.dt,
            acceleration=accel,
        )
        t = t + 1
        x, y = next_ego.position[0], next_ego.position[1]
        collision = collided(next_ego, next_traffic)
        off_road = (y - 0.5 * CAR_WIDTH < 0.0) | (y + 0.5 * CAR_WIDTH > self.lanes * LANE_WIDTH) | (x < 0.0)
        goal = x >= self.goal_x
        time_out = t >= self.horizon
        first = {
            "collision": collision,
            "off_road": off_road & ~collision,
            "goal": goal & ~collision & ~off_road,
            "time_out": time_out & ~collision & ~off_road & ~goal,
        }  # the ending that counts; fmt: skip
        reward = sum(jnp.where(ended, REWARDS[name], 0.0) for name, ended in first.items())
        flags = jnp.stack([goal, time_out, collision, off_road]).astype(jnp.float32)
        advance = x - ego.position[0]  # the distance to the goal gained this step
        friction = (jnp.linalg.norm(accel) > self.a_max).astype(jnp.float32)
        obs = self.observe(next_ego, next_traffic, t, advance, flags, friction)
        parts = self.costs(obs)
        done = (collision | off_road | goal | time_out).astype(jnp.float32)
        return state.replace(
            pipeline_state={"ego": next_ego, "traffic": next_traffic, "t": t},
            obs=obs,
            reward=reward,
            done=jnp.maximum(state.done, done),
            info=state.info | {"cost": self.true_cost(parts), "cost_velocity": parts["velocity"],
                               "cost_distance": parts["distance"], "rng": rng},
        )  # fmt: skip

    def observe(self, ego: Ego, traffic: Traffic, t, advance, flags, friction) -> jax.Array:
        """The (74,) observation (`FEATURES`) of a state; `flags` = (goal, time-out, collision, off-road)."""
        x, y = ego.position[0], ego.position[1]
        lane = lane_of(y, self.lanes)
        centre = (lane + 0.5) * LANE_WIDTH
        speed = jnp.linalg.norm(ego.velocity)
        heading = jnp.where(speed > 0.1, jnp.arctan2(ego.velocity[1], ego.velocity[0]), 0.0)
        v_rel, p_rel, present = surrounding(ego, traffic, self.lanes)
        ahead = jnp.asarray(REFERENCE_SAMPLES)
        reference = ego_frame(jnp.stack([x + ahead, jnp.full_like(ahead, centre)], axis=-1), ego, heading)
        sides = jnp.array([1.0, 0.0, -1.0])  # left, same, right lane centres, at 0 and 25 m ahead
        along = x + jnp.array([0.0, 25.0])
        lane_points = jnp.stack([jnp.stack([along, jnp.full((2,), centre + side * LANE_WIDTH)], -1) for side in sides])
        exists = ((lane + sides >= 0) & (lane + sides < self.lanes))[:, None, None]
        lane_points = jnp.where(exists, ego_frame(lane_points, ego, heading), 0.0)
        goal_distance = self.goal_x - x
        zero = jnp.zeros(())
        return jnp.concatenate([
            jnp.stack([goal_distance, advance, zero, zero, flags[0], flags[1]]),
            ego.velocity, ego.acceleration, jnp.stack([friction, (self.horizon - t).astype(jnp.float32)]),
            v_rel, p_rel, present,
            jnp.stack([flags[2], flags[3], centre + 0.5 * LANE_WIDTH - y, y - (centre - 0.5 * LANE_WIDTH),
                       self.lanes * LANE_WIDTH - y, y, y - centre, zero]),
            reference.reshape(-1), jnp.full((len(REFERENCE_SAMPLES),), -heading),
            lane_points.reshape(-1), jnp.where(exists[:, :, 0], -heading, 0.0).repeat(2, axis=1).reshape(-1),
            jnp.stack([goal_distance, centre - y, goal_distance / jnp.maximum(ego.velocity[0], 1.0)]),
        ])  # fmt: skip

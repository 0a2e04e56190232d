import jax

from envs.point_wall import PointWall
from experiments.random_policy import random_policy_metrics


def test_random_policy_violates_where_the_drift_reaches_the_wall_and_never_beyond_reach():
    key = jax.random.PRNGKey(0)
    near = random_policy_metrics(PointWall(), key, 16)  # the drift alone carries x past -0.5 in ~10 steps
    far = random_policy_metrics(PointWall(wall=100.0), key, 16)  # |v| < 1.2: 50 steps move x by under 60
    assert near["violation_rate"] == 1.0 and far["violation_rate"] == 0.0
    assert near["return"] == far["return"] > 0  # the wall's place changes the cost, never the reward

"""Learning thresholds that a broken method fails (Gridworld setting 1, p_s = 0.01)."""

from uaicrl_jax.config import TrainConfig, override
from uaicrl_jax.runner.train import train


def run(tmp_path, method):
    config = override(TrainConfig(), [f"method={method}", f"out={tmp_path / method}", "loop.eval_episodes=100"])
    return train(config, log=lambda _: None)["summary"]


def test_icrl_learns_to_avoid_the_constraint_the_unconstrained_solver_violates(tmp_path):
    unconstrained = run(tmp_path, "pi")
    inferred = run(tmp_path, "icrl")
    assert unconstrained["violation_rate"]["mean"] > 0.9  # the short way crosses the constrained row
    assert inferred["violation_rate"]["mean"] < 0.25 * unconstrained["violation_rate"]["mean"]
    assert inferred["feasible_reward"]["mean"] > unconstrained["feasible_reward"]["mean"] + 0.3

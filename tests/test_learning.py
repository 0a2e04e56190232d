"""Learning thresholds that a broken method fails (Gridworld setting 1, p_s = 0.01)."""

from uaicrl_jax.config import TrainConfig, override
from uaicrl_jax.runner.train import train


def run(tmp_path, method):
    config = override(TrainConfig(), [f"method={method}", f"out={tmp_path / method}", "loop.eval_episodes=100"])
    return train(config, log=lambda _: None)["summary"]


def test_icrl_learns_to_avoid_the_constraint_the_unconstrained_solver_violates(tmp_path):
    """ICRL's own policy (the paper's protocol) learns to keep off the constrained row that the
    unconstrained solver crosses, and its cost covers that row. Its greedy re-solve is not asserted:
    with demonstrations that take the shortest safe route, ICRL's cost saturates on much of the
    expert's own route too (the paper's ICRL violates 0.53 of the time on this cell, Table 2), the
    expert budget under that cost then affords the row, and the re-solve crosses it on some seeds."""
    unconstrained = run(tmp_path, "pi")
    inferred = run(tmp_path, "icrl")
    assert unconstrained["exact_violation_rate"]["mean"] > 0.9  # the short way crosses the constrained row
    assert inferred["own_exact_violation_rate"]["mean"] < 0.5 * unconstrained["exact_violation_rate"]["mean"]
    assert inferred["recall"]["mean"] == 1.0  # cost above 0.5 on every constrained cell, every seed


def test_uaicrl_avoids_the_constraint_and_recovers_the_constrained_cells(tmp_path):
    from uaicrl_jax.config import method_config

    out = tmp_path / "uaicrl"
    results = train(method_config("uaicrl", [f"out={out}", "loop.eval_episodes=100"]), log=lambda _: None)
    unconstrained = run(tmp_path, "pi")
    assert results["summary"]["violation_rate"]["mean"] < 0.25 * unconstrained["violation_rate"]["mean"]
    import numpy as np

    from uaicrl_jax.runner.logging import read_metrics

    table = read_metrics(out / "metrics.csv")
    final = {name: values[-1] for name, values in table.items()}
    # learned cost above 0.5 on the constrained cells, on average over seeds
    assert np.mean(final["constraint/cost_constrained_cells"]) > 0.5
    # and below 0.5 on the free cells the expert walks through
    assert np.mean(final["constraint/cost_expert_cells"]) < 0.5

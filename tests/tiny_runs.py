"""The tiny Gridworld runs that tests/test_train.py and tests/test_faults.py train, the fastest
`uaicrl train` flags, and the comparison of two runs' results."""

import numpy as np

from uaicrl_jax.config import method_config

TINY = [
    "seeds=0,1",
    "loop.iterations=4",
    "loop.iterations_per_call=2",
    "loop.nominal_episodes=6",
    "loop.eval_episodes=20",
    "constraint.backward_iters=3",
    "solver.iterations=3",
    "expert.episodes=5",
    "ftg.expert_steps=10",
    "ftg.nominal_steps=3",
    "ftg.generated=3",
]
# The tiny run above (without its FTG sizes) as a sweep spec's [fixed] lines
TINY_FIXED = """seeds = [0, 1]
"loop.iterations" = 4
"loop.iterations_per_call" = 2
"loop.nominal_episodes" = 6
"loop.eval_episodes" = 20
"constraint.backward_iters" = 3
"solver.iterations" = 3
"expert.episodes" = 5
"""
FAST = ["--seeds", "1", "--iterations", "1", "--set", "loop.eval_episodes=5", "--set", "expert.episodes=3"]


def tiny(out, *extra, method="icrl"):
    """The config of a tiny run into `out` (4 iterations in chunks of 2, seeds 0 and 1)."""
    return method_config(method, [*TINY, f"out={out}", *extra])


def quiet(_):
    """A `log` that prints nothing."""


def assert_same_results(grouped: dict, alone: dict) -> None:
    """Every per-seed number of `grouped` is `alone`'s to float32 rounding (a trajectory that went
    another way moves an episode statistic by far more)."""
    for mine, theirs in zip(grouped["per_seed"], alone["per_seed"], strict=True):
        assert mine.keys() == theirs.keys()
        for name, value in theirs.items():
            np.testing.assert_allclose(mine[name], value, rtol=1e-5, atol=1e-6, err_msg=name)

import os

import pytest

# One thread per op: two pytest workers share the two cores. XLA keeps its default optimisation
# level: without LLVM's optimisations the MuJoCo programs compile no faster on jax 0.10.2 (UAICRL
# on Biased Pendulum: 223 s at level 0, 233 s at the default) and the Gridworld runs run 3x slower
# (the default UAICRL run of tests/test_learning.py: 340 s against 135 s).
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path_factory, monkeypatch):
    """Expert files made by tests go to a temporary cache, shared within the session."""
    monkeypatch.setenv("UAICRL_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))

import os

import pytest

# One thread per op (two pytest workers share the two cores), and XLA's CPU backend without LLVM's
# optimisations: the tests' time is mostly compiles (MJX steps inlined into whole programs), and on
# the 2-core machine this took pytest in `.ci/run` from 28.3 to 22.4 minutes (session 11). Runs
# outside the tests keep XLA's defaults.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false --xla_backend_optimization_level=0")


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path_factory, monkeypatch):
    """Expert files made by tests go to a temporary cache, shared within the session."""
    monkeypatch.setenv("UAICRL_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))

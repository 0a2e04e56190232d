import os

import pytest

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path_factory, monkeypatch):
    """Expert files made by tests go to a temporary cache, shared within the session."""
    monkeypatch.setenv("UAICRL_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))

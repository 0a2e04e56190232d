import os
import shutil
import tempfile

import pytest

import envs

# One thread per op: two pytest workers share the two cores. XLA keeps its default optimisation
# level: without LLVM's optimisations the MuJoCo programs compile no faster on jax 0.10.2 (UAICRL
# on Biased Pendulum: 223 s at level 0, 233 s at the default) and the Gridworld runs run 3x slower
# (the default UAICRL run of tests/test_learning.py: 340 s against 135 s).
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
envs.use_plain_cpu_scheduler()  # as the CLI does: the MJX tests step many envs in-process


def pytest_configure(config):
    """One persistent XLA compilation cache for the whole session, empty at its start: tests that build
    the same program again (a rerun, a resume, a subprocess, the other worker) load it instead of
    compiling it. The xdist workers and the tests' subprocesses inherit the folder from this process."""
    if hasattr(config, "workerinput") or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return
    config.jax_cache_dir = tempfile.mkdtemp(prefix="uaicrl-test-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = config.jax_cache_dir


def pytest_unconfigure(config):
    if hasattr(config, "jax_cache_dir"):
        shutil.rmtree(config.jax_cache_dir, ignore_errors=True)
        del os.environ["JAX_COMPILATION_CACHE_DIR"]


@pytest.fixture(autouse=True)
def isolated_cache(tmp_path_factory, monkeypatch):
    """Expert files made by tests go to a temporary cache, shared within the session."""
    monkeypatch.setenv("UAICRL_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def expert_file(tmp_path_factory):
    """A Gridworld expert file: setting 1, random rate 0.01 (the CLI's defaults), 6 episodes."""
    import envs
    from uaicrl_jax import experts

    env = envs.make("gridworld", setting=1, random_rate=0.01)
    arrays, meta = experts.generate(env, 6, seed=0)
    return experts.save(tmp_path_factory.mktemp("experts") / "s1.npz", arrays, meta)

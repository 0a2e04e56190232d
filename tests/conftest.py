import os
import shutil
import tempfile

import pytest

import envs

# One thread per op: two pytest workers share the two cores. LLVM at -O1 (XLA's default is -O2): on
# jax 0.10.2 it halves the compile of a program without MuJoCo (UAICRL's point-wall chunk: 54 -> 32 s,
# its init 25 -> 11 s) and runs it as fast (5.0 -> 4.7 s); a MuJoCo program's compile is mostly XLA's
# own passes and gains less (UAICRL on Biased Pendulum 107 -> 98 s). Level 0 compiles faster still but
# runs 2.6x slower. XLA's older elemental emitters for fusions (`xla_cpu_use_fusion_emitters=false`)
# compile faster again and run as fast: UAICRL on Biased Pendulum compiles in 72 s instead of 89 s, its
# test takes 100 s instead of 122 s. The CLI keeps XLA's defaults.
os.environ.setdefault(
    "XLA_FLAGS",
    "--xla_cpu_multi_thread_eigen=false --xla_backend_optimization_level=1 --xla_cpu_use_fusion_emitters=false",
)
envs.use_plain_cpu_scheduler()  # as the CLI does: the MJX tests step many envs in-process


def pytest_configure(config):
    """One persistent XLA compilation cache for the whole session, empty at its start: tests that build
    the same program again (a rerun, a resume, a subprocess, the other worker) load it instead of
    compiling it. The xdist workers and the tests' subprocesses inherit the folder from this process."""
    if hasattr(config, "workerinput") or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return
    config.jax_cache_dir = tempfile.mkdtemp(prefix="uaicrl-test-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = config.jax_cache_dir
    # every compile, not only those over JAX's default 1 s: the tests rebuild many small programs
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")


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

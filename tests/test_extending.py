"""A user's own environment and constraint model (experiments/custom_task.py), registered from its
module alone and run through `uaicrl_jax.train` and through `uaicrl --import FILE train`: what
README's "Extending" section and docs/extending.md promise."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from experiments.custom_task import Corridor, LinearLogit
from uaicrl_jax import experts, programs, train
from uaicrl_jax.config import ConfigError, method_config, override, validate
from uaicrl_jax.presets import icrl_preset
from uaicrl_jax.rollout import rollout_episodes
from uaicrl_jax.runner.train import make_env

TINY = ["ppo.num_envs=8", "ppo.rollout_steps=10", "ppo.minibatches=2", "loop.forward_updates=2", "loop.iterations=2",
        "loop.iterations_per_call=1", "loop.nominal_episodes=4", "loop.eval_episodes=4", "loop.nominal_buffer=8",
        "constraint.model=linear-logit", "constraint.use_action=True"]  # fmt: skip


def test_a_registered_environment_and_constraint_model_run_through_train(tmp_path):
    env = envs.make("corridor")
    assert envs.kind("corridor") == "continuous" and not envs.is_tabular(env)
    cautious = lambda key, state: jnp.full(1, 0.25)  # noqa: E731  x reaches 0.25 < 0.3: never pays
    traj = jax.jit(lambda key: rollout_episodes(env, cautious, key, 4, env.horizon))(jax.random.PRNGKey(0))
    arrays, per_episode = experts.episode_arrays(traj)
    path = experts.save(tmp_path / "expert.npz", arrays, experts.episode_meta(env, per_episode, 0, "scripted"))

    preset = icrl_preset("icrl", "corridor", noise_std=0.0)  # what `uaicrl train --env corridor` starts from
    config = override(preset, [*TINY, f"expert.path={path}", f"out={tmp_path / 'run'}"])
    program = programs.build(config, make_env(config))
    assert isinstance(program.constraint, LinearLogit)
    assert program.constraint.logit_coeff == preset.constraint.logit_coeff > 0  # it reads the penalty it registered
    params, _ = program.constraint.init(jax.random.PRNGKey(0), 1, 1)
    assert [leaf.shape for leaf in jax.tree.leaves(params)] == [(1,), (2, 1)]  # one bias, one weight per input

    results = train(config)
    assert results["method"] == "icrl" and len(results["per_seed"]) == 1
    stored = json.loads((tmp_path / "run" / "config.json").read_text())["config"]
    assert stored["env"]["name"] == "corridor" and stored["constraint"]["model"] == "linear-logit"
    assert np.isfinite(results["per_seed"][0]["feasible_reward"])


def test_unknown_names_are_refused_with_the_registered_ones():
    with pytest.raises(ValueError, match="unknown environment 'nowhere'; available: .*corridor"):
        envs.make("nowhere")
    with pytest.raises(ConfigError, match="unknown environment 'nowhere'; available: biased-pendulum, .*gridworld"):
        validate(method_config("icrl", ["env.name=nowhere"]))
    with pytest.raises(ConfigError, match="constraint.model 'nothing' is not one of icrl, .*linear-logit"):
        validate(method_config("icrl", ["constraint.model=nothing"]))
    with pytest.raises(ValueError, match="environment 'corridor' is already registered"):
        envs.register("corridor", Corridor)
    with pytest.raises(ValueError, match="kind='grid' is not one of tabular, continuous"):
        envs.register("another", Corridor, kind="grid")


def test_every_solver_family_an_env_can_register_has_a_program_builder():
    assert set(programs.BUILDERS) == set(envs.KINDS)


def test_a_task_from_a_file_trains_from_the_command_line(tmp_path, capsys):
    from uaicrl_jax.runner.cli import main

    tiny = [arg for value in TINY[:3] for arg in ("--set", value)]
    argv = ["train", "--env", "corridor", "--method", "ppo-lag", "--seeds", "1", "--iterations", "2", *tiny,
            "--set", "loop.eval_episodes=4", "--out", str(tmp_path / "run")]  # fmt: skip
    assert main(["--import", "experiments/custom_task.py", *argv]) == 0
    assert json.loads((tmp_path / "run" / "results.json").read_text())["env"] == "corridor"
    assert main(["--import", str(tmp_path / "nowhere.py"), *argv]) == 2
    assert f"--import {str(tmp_path / 'nowhere.py')!r}: no such file" in capsys.readouterr().err
    assert main(["--import", "no_such_module_here", *argv]) == 2
    assert "--import 'no_such_module_here': no module of that name" in capsys.readouterr().err


def slide_env():
    """A Brax `Env` without physics: x moves by 0.1 a, is paid its progress, and reports the cost
    1 beyond x = 0.35 in its state's info (as a user's Brax env would)."""
    from brax.envs.base import Env
    from brax.envs.base import State as BraxState

    class Slide(Env):
        observation_size = property(lambda self: 1)
        action_size = property(lambda self: 1)
        backend = property(lambda self: "none")

        def reset(self, rng):
            zero = jnp.zeros(())
            return BraxState(pipeline_state=None, obs=jnp.zeros(1), reward=zero, done=zero, info={"cost": zero})

        def step(self, state, action):
            x = state.obs + 0.1 * jnp.clip(action, -1.0, 1.0)
            cost = (x[0] > 0.35).astype(jnp.float32)
            return state.replace(obs=x, reward=x[0] - state.obs[0], info={"cost": cost})

    return Slide()


def test_a_brax_env_with_its_cost_in_info_is_a_task_that_trains(tmp_path):
    task = envs.BraxTask(slide_env(), "brax-slide", horizon=10)
    forward = lambda key, state: jnp.ones(1)  # noqa: E731
    traj = jax.jit(lambda key: rollout_episodes(task, forward, key, 2, 12))(jax.random.PRNGKey(0))
    np.testing.assert_allclose(traj.cost[0], [0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0])  # x = 0.4 .. 1.0, then ended
    np.testing.assert_allclose(traj.truncated[0], [0] * 9 + [1, 0, 0])
    assert float(traj.valid[0].sum()) == 10.0
    with pytest.raises(ValueError, match="reports no 'danger' in its state's info or metrics .info has cost."):
        rollout_episodes(
            envs.BraxTask(slide_env(), "brax-slide", cost_key="danger"), forward, jax.random.PRNGKey(0), 1, 2
        )
    if "brax-slide" not in envs.names():
        envs.register("brax-slide", lambda **options: envs.BraxTask(slide_env(), "brax-slide", horizon=10))
    config = method_config("ppo-lag", ["env.name=brax-slide", *TINY[:3], "loop.iterations=2", "loop.eval_episodes=4",
                                       f"out={tmp_path / 'run'}"])  # fmt: skip
    results = train(config)
    assert results["env"] == "brax-slide" and np.isfinite(results["per_seed"][0]["feasible_reward"])

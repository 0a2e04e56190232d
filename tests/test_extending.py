"""A user's own environment and constraint model, registered from this module alone and run through
`uaicrl_jax.train`: what README's "Extending" section promises."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.core import State, continuous_constraint_inputs
from uaicrl_jax import constraints, experts, programs, train
from uaicrl_jax.config import ConfigError, method_config, override, validate
from uaicrl_jax.constraints.icrl import ICRLConstraint
from uaicrl_jax.networks import MLP
from uaicrl_jax.presets import icrl_preset
from uaicrl_jax.rollout import rollout_episodes
from uaicrl_jax.runner.train import make_env


@dataclasses.dataclass(frozen=True, eq=False)
class Corridor:
    """A point at x moves by 0.1 a per step (a in [-1, 1]) and is paid its progress to the right;
    the true cost is 1 beyond x = 0.3. Ten steps per episode."""

    name: str = "test-corridor"
    horizon: int = 10
    action_low = np.array([-1.0], np.float32)
    action_high = np.array([1.0], np.float32)
    observation_size = 1
    action_size = 1

    def options(self) -> dict:
        return {"horizon": self.horizon}

    def constraint_inputs(self, obs, action, next_obs):
        return continuous_constraint_inputs(next_obs, action, self.action_low, self.action_high)

    def reset(self, key: jax.Array) -> State:
        zero = jnp.zeros(())
        info = {"cost": zero, "truncation": zero, "rng": key, "t": jnp.zeros((), jnp.int32)}
        return State(pipeline_state=None, obs=jnp.zeros(1), reward=zero, done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        obs = state.obs + 0.1 * jnp.clip(action, -1.0, 1.0)
        t = state.info["t"] + 1
        truncation = (t >= self.horizon).astype(jnp.float32)
        cost = (obs[0] > 0.3).astype(jnp.float32)
        info = state.info | {"cost": cost, "truncation": truncation, "t": t}
        return state.replace(obs=obs, reward=obs[0] - state.obs[0], done=truncation, info=info)


@dataclasses.dataclass(frozen=True)
class LinearLogit(ICRLConstraint):
    """ICRL's maximum-entropy likelihood over a linear logit of (s', a): a model in four lines."""

    @property
    def network(self) -> MLP:
        return MLP((), 1)


if "test-corridor" not in envs.names():  # a module may be imported twice by a test runner
    envs.register("test-corridor", Corridor, kind="continuous")
    linear = lambda section, **shared: LinearLogit(**shared, logit_coeff=section.logit_coeff)  # noqa: E731
    constraints.register("test-linear", linear, reads=["logit_coeff"])

TINY = ["ppo.num_envs=8", "ppo.rollout_steps=10", "ppo.minibatches=2", "loop.forward_updates=2", "loop.iterations=2",
        "loop.iterations_per_call=1", "loop.nominal_episodes=4", "loop.eval_episodes=4", "loop.nominal_buffer=8",
        "constraint.model=test-linear", "constraint.use_action=True"]  # fmt: skip


def test_a_registered_environment_and_constraint_model_run_through_train(tmp_path):
    env = envs.make("test-corridor")
    assert envs.kind("test-corridor") == "continuous" and not envs.is_tabular(env)
    cautious = lambda key, state: jnp.full(1, 0.25)  # noqa: E731  x reaches 0.25 < 0.3: never pays
    traj = jax.jit(lambda key: rollout_episodes(env, cautious, key, 4, env.horizon))(jax.random.PRNGKey(0))
    arrays, per_episode = experts.episode_arrays(traj)
    path = experts.save(tmp_path / "expert.npz", arrays, experts.episode_meta(env, per_episode, 0, "scripted"))

    preset = icrl_preset("icrl", "test-corridor", noise_std=0.0)  # what `uaicrl train --env test-corridor` starts from
    config = override(preset, [*TINY, f"expert.path={path}", f"out={tmp_path / 'run'}"])
    program = programs.build(config, make_env(config))
    assert isinstance(program.constraint, LinearLogit)
    assert program.constraint.logit_coeff == preset.constraint.logit_coeff > 0  # it reads the penalty it registered
    params, _ = program.constraint.init(jax.random.PRNGKey(0), 1, 1)
    assert [leaf.shape for leaf in jax.tree.leaves(params)] == [(1,), (2, 1)]  # one bias, one weight per input

    results = train(config)
    assert results["method"] == "icrl" and len(results["per_seed"]) == 1
    stored = json.loads((tmp_path / "run" / "config.json").read_text())["config"]
    assert stored["env"]["name"] == "test-corridor" and stored["constraint"]["model"] == "test-linear"
    assert np.isfinite(results["per_seed"][0]["feasible_reward"])


def test_unknown_names_are_refused_with_the_registered_ones():
    with pytest.raises(ValueError, match="unknown environment 'nowhere'; available: .*test-corridor"):
        envs.make("nowhere")
    with pytest.raises(ConfigError, match="unknown environment 'nowhere'; available: biased-pendulum, .*gridworld"):
        validate(method_config("icrl", ["env.name=nowhere"]))
    with pytest.raises(ConfigError, match="constraint.model 'nothing' is not one of icrl, .*test-linear"):
        validate(method_config("icrl", ["constraint.model=nothing"]))
    with pytest.raises(ValueError, match="environment 'test-corridor' is already registered"):
        envs.register("test-corridor", Corridor)
    with pytest.raises(ValueError, match="kind='grid' is not one of tabular, continuous"):
        envs.register("another", Corridor, kind="grid")


def test_every_solver_family_an_env_can_register_has_a_program_builder():
    assert set(programs.BUILDERS) == set(envs.KINDS)

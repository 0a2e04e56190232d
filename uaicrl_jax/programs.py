"""A run's program from its config: the builder of the env's registry kind (`BUILDERS`: the tabular
`icrl.Program`, `icrl_continuous.ContinuousProgram`), with the method's constraint model (from the
`constraints` registry) and FTG.

    build(config, env) -> program        resolved(config) -> the config as the program runs it
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import envs
from uaicrl_jax import constraints, icrl, methods, policy_iteration
from uaicrl_jax.config import FTGConfig, TrainConfig, model_name
from uaicrl_jax.ftg.continuous import ContinuousFTG
from uaicrl_jax.ftg.discrete import DiscreteFTG
from uaicrl_jax.icrl_continuous import ContinuousProgram, solver_config


def constraint_model(config: TrainConfig, one_hot_inputs: bool = True, use_action: bool = False):
    """The run's constraint model (`config.model_name`, registered in `constraints`) with its constraint
    section; Gridworld inputs are one-hot cells, continuous ones are not."""
    c = config.constraint
    shared = dict(
        hidden=tuple(c.hidden),
        learning_rate=c.learning_rate,
        backward_iters=c.backward_iters,
        reg_coeff=c.reg_coeff,
        importance_sampling=c.importance_sampling,
        target_kl_old_new=c.target_kl_old_new,
        target_kl_new_old=c.target_kl_new_old,
        one_hot_inputs=one_hot_inputs,
        use_action=use_action,
    )
    return constraints.make(model_name(config), c, **shared)


def flow_settings(f: FTGConfig) -> dict:
    """The FTG section's settings that the discrete and the continuous flows share."""
    return dict(hidden=tuple(f.hidden), learning_rate=f.learning_rate, eps=f.eps, reward_scale=f.reward_scale)


def resolved(config: TrainConfig) -> TrainConfig:
    """The config as the program runs it, which config.json records: on a continuous task its `ppo`
    section becomes the forward solver the method derives from it (`icrl_continuous.solver_config`:
    critic, risk from the `solver` section, multiplier rule), the run returns its last iteration
    (`loop.selection` is the Gridworld's) and a MuJoCo task's physics mode is the one it steps with
    (`envs.DEFAULT_PHYSICS` where none is set). Applying it twice changes nothing."""
    if envs.kind(config.env.name) == "tabular":
        return config
    loop = dataclasses.replace(config.loop, selection="last")
    env = config.env
    if env.physics is None and env.name in envs.DEFAULT_PHYSICS:
        env = dataclasses.replace(env, physics=envs.DEFAULT_PHYSICS[env.name])
    return dataclasses.replace(config, env=env, ppo=solver_config(config, methods.METHODS[config.method]), loop=loop)


def build(config: TrainConfig, env) -> icrl.AlgorithmOne:
    """The program of a run, by the builder of its env's registry kind (`envs.kind`)."""
    return BUILDERS[envs.kind(env.name)](config, env, methods.METHODS[config.method])


def build_tabular(config: TrainConfig, env, method: methods.Method) -> icrl.Program:
    """Algorithm 1 solved exactly: (distributional) Lagrangian policy iteration on the known model."""
    s, f = config.solver, config.ftg
    ftg = None
    if method.augment:
        ftg = DiscreteFTG(env, **flow_settings(f), expert_steps=f.expert_steps, nominal_steps=f.nominal_steps)
    return icrl.Program(
        env=env,
        method=method,
        solver_spec=policy_iteration.SolverSpec(
            distributional=method.distributional,
            risk_measure=s.risk_measure if method.distributional else "expectation",
            num_quantiles=s.num_quantiles,
            iterations=s.iterations,
            dp_sweeps=s.dp_sweeps,
            projection=s.projection,
            backup=s.backup,
        ),
        constraint=constraint_model(config),
        nominal_episodes=config.loop.nominal_episodes,
        initial_multiplier=s.lagrange_init,
        ftg=ftg,
        generated=f.generated,
        generated_weight=f.generated_weight,
        buffer_size=config.loop.nominal_buffer,
        expected_entries=config.constraint.expected_entries,
        expert_budget=config.solver.budget_from == "expert",
        selection=config.loop.selection,
        final_solve_rule=s.final_solve,
        eval_temperature=s.eval_temperature,
    )


def build_continuous(config: TrainConfig, env, method: methods.Method) -> ContinuousProgram:
    """Algorithm 1 with PPO-Lag / DLPO as the forward step (the solver alone for a method that learns no cost)."""
    f = config.ftg
    ftg = None
    if method.augment:
        ftg = ContinuousFTG(
            obs_size=env.observation_size,
            action_low=tuple(float(v) for v in env.action_low),
            action_high=tuple(float(v) for v in env.action_high),
            **flow_settings(f),
            sampled_actions=f.sampled_actions,
            candidates=f.candidates,
            batch_trajectories=f.batch_trajectories,
        )
    return ContinuousProgram(
        env=env,
        method=method,
        constraint=constraint_model(config, one_hot_inputs=False, use_action=config.constraint.use_action),
        ppo=solver_config(config, method),
        forward_updates=config.loop.forward_updates,
        nominal_episodes=config.loop.nominal_episodes,
        buffer_size=config.loop.nominal_buffer,
        ftg=ftg,
        generated=f.generated,
        generated_weight=f.generated_weight,
        expert_steps=f.expert_steps,
        nominal_steps=f.nominal_steps,
        expert_budget=config.solver.budget_from == "expert",
        resolve_updates=config.loop.resolve_updates,
        reset_policy_std=config.loop.reset_policy_std,
    )


# A program builder per solver family (`envs.KINDS`): (config, env, method) -> the run's program
BUILDERS: dict[str, Callable[[TrainConfig, Any, methods.Method], icrl.AlgorithmOne]] = {
    "tabular": build_tabular,
    "continuous": build_continuous,
}

"""The ICRL loop (Algorithm 1) as one pure function per iteration, written once for every method.

    iteration(state, params, expert) -> (state, metrics)

1. the per-cell cost the solver sees: none (`pi`), the true constraint (`pi-lag`, `dlpo`) or the
   learned model's c(s') = 1 - p(feasible | s') (`icrl`);
2. forward: Lagrangian policy iteration under the known model (distributional for `dlpo`);
3. sample nominal trajectories with the soft (maximum-entropy) policy in the environment;
4. backward: `fit` the constraint model on expert vs nominal trajectories (learned methods only),
   then decay its learning rate;
5. metrics of the nominal episodes with the TRUE constraint, solver and model diagnostics.

`chunk(length)` scans `length` iterations inside one compiled call and vmaps it over seeds, so a
run is a handful of calls with logging and checkpoints in between. Nothing inside touches the host.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct

from uaicrl_jax import metrics, policy_iteration, rollout, tabular
from uaicrl_jax.config import TrainConfig
from uaicrl_jax.constraints import ConstraintBatch, ICRLConstraint
from uaicrl_jax.constraints.base import scale_learning_rate


@dataclasses.dataclass(frozen=True)
class Method:
    name: str
    cost_source: str  # "none" | "true" | "learned"
    distributional: bool


METHODS = {
    "pi": Method("pi", "none", False),
    "pi-lag": Method("pi-lag", "true", False),
    "dlpo": Method("dlpo", "true", True),
    "icrl": Method("icrl", "learned", False),
}


@struct.dataclass
class LoopState:
    solver: policy_iteration.SolverState
    constraint_params: Any
    constraint_opt_state: Any
    key: jax.Array
    iteration: jax.Array


@struct.dataclass
class DynamicParams:
    """Every value `vmap` could sweep; built from the config by `dynamic_params`."""

    solver: policy_iteration.SolverParams
    constraint_lr_decay: jax.Array


def dynamic_params(config: TrainConfig) -> DynamicParams:
    s = config.solver
    unconstrained = METHODS[config.method].cost_source == "none"
    return DynamicParams(
        solver=policy_iteration.SolverParams(
            gamma=jnp.float32(s.gamma),
            temperature=jnp.float32(s.temperature),
            budget=jnp.float32(s.budget),
            lagrange_lr=jnp.float32(0.0 if unconstrained else s.lagrange_lr),
            lagrange_max=jnp.float32(s.lagrange_max),
            risk_level=jnp.float32(s.risk_level),
        ),
        constraint_lr_decay=jnp.float32(config.constraint.lr_decay),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Program:
    """Everything static about a run: env, method, shapes, loop lengths."""

    env: Any
    method: Method
    solver_spec: policy_iteration.SolverSpec
    constraint: ICRLConstraint
    nominal_episodes: int
    initial_multiplier: float

    @property
    def model(self) -> tabular.TabularModel:
        return tabular.model_of(self.env)

    @property
    def true_cost(self) -> jax.Array:
        return jnp.asarray(self.env.constrained_cells)

    def learned_cost(self, constraint_params: Any) -> jax.Array:
        """(S,) learned cost of entering each cell."""
        cells = jnp.arange(self.env.num_states)
        features = self.env.cell_features(cells)
        return self.constraint.cost(constraint_params, features, jnp.zeros((cells.shape[0], self.env.action_size)))

    def cost_per_cell(self, constraint_params: Any) -> jax.Array:
        if self.method.cost_source == "true":
            return self.true_cost
        if self.method.cost_source == "learned":
            return self.learned_cost(constraint_params)
        return jnp.zeros(self.env.num_states)

    def init(self, seed_key: jax.Array) -> LoopState:
        constraint_key, loop_key = jax.random.split(seed_key)
        params, opt_state = self.constraint.init(constraint_key, self.env.num_states, self.env.action_size)
        multiplier = 0.0 if self.method.cost_source == "none" else self.initial_multiplier
        return LoopState(
            solver=policy_iteration.init_state(self.model, self.solver_spec, multiplier),
            constraint_params=params,
            constraint_opt_state=opt_state,
            key=loop_key,
            iteration=jnp.zeros((), jnp.int32),
        )

    def iteration(self, state: LoopState, params: DynamicParams, expert: ConstraintBatch):
        key, rollout_key, fit_key = jax.random.split(state.key, 3)
        cost_next = self.cost_per_cell(state.constraint_params)

        # FORWARD: constrained policy optimisation against the current cost
        solver_state, solver_metrics = policy_iteration.solve(
            self.model, cost_next, self.solver_spec, params.solver, state.solver
        )

        # SAMPLE nominal trajectories with the soft policy
        act = rollout.tabular_action_fn(self.env, solver_state.policy)
        traj = rollout.rollout_episodes(self.env, act, rollout_key, self.nominal_episodes, self.env.horizon)
        step_metrics = {**metrics.summarize(traj, "train/"), **solver_metrics}
        step_metrics["train/env_steps"] = jnp.sum(traj.valid)

        # BACKWARD: constraint inference
        constraint_params, opt_state = state.constraint_params, state.constraint_opt_state
        if self.method.cost_source == "learned":
            nominal = ConstraintBatch(*self.env.constraint_inputs(traj.obs, traj.action, traj.next_obs), traj.valid)
            constraint_params, opt_state, fit_metrics = self.constraint.fit(
                constraint_params, opt_state, expert, nominal, fit_key
            )
            opt_state = scale_learning_rate(opt_state, params.constraint_lr_decay)
            step_metrics.update(fit_metrics)
            step_metrics.update(cost_map_metrics(self.learned_cost(constraint_params), self.true_cost))

        new_state = LoopState(solver_state, constraint_params, opt_state, key, state.iteration + 1)
        return new_state, step_metrics

    def chunk(self, length: int) -> Callable:
        """(states, params, expert) -> (states, metrics (seeds, length)): `length` iterations, seeds vmapped."""

        def run_one(state, params, expert):
            return jax.lax.scan(lambda s, _: self.iteration(s, params, expert), state, None, length=length)

        return jax.vmap(run_one, in_axes=(0, None, None))

    def evaluation_policy(self, state: LoopState, temperature: jax.Array) -> jax.Array:
        return tabular.improve(state.solver.objective, temperature)

    def evaluate(self, state: LoopState, key: jax.Array, episodes: int, temperature: jax.Array) -> dict:
        """(episodes,) per-episode metrics of fresh episodes, TRUE constraint."""
        act = rollout.tabular_action_fn(self.env, self.evaluation_policy(state, temperature))
        traj = rollout.rollout_episodes(self.env, act, key, episodes, self.env.horizon)
        return metrics.per_episode(traj)


def cost_map_metrics(learned: jax.Array, true: jax.Array) -> dict[str, jax.Array]:
    """Mean learned cost on the truly constrained and on the free cells; share classified right at 0.5."""
    constrained, free = true > 0.5, true <= 0.5
    mean_on = lambda mask: jnp.sum(learned * mask) / jnp.maximum(jnp.sum(mask), 1)  # noqa: E731
    return {
        "constraint/cost_constrained_cells": mean_on(constrained),
        "constraint/cost_free_cells": mean_on(free),
        "constraint/cell_accuracy": jnp.mean((learned > 0.5) == constrained),
    }


def build(config: TrainConfig, env) -> Program:
    s, c = config.solver, config.constraint
    method = METHODS[config.method]
    return Program(
        env=env,
        method=method,
        solver_spec=policy_iteration.SolverSpec(
            distributional=method.distributional,
            risk_measure=s.risk_measure if method.distributional else "expectation",
            num_quantiles=s.num_quantiles,
            iterations=s.iterations,
            dp_sweeps=s.dp_sweeps,
            projection=s.projection,
        ),
        constraint=ICRLConstraint(
            hidden=tuple(c.hidden),
            learning_rate=c.learning_rate,
            backward_iters=c.backward_iters,
            reg_coeff=c.reg_coeff,
            importance_sampling=c.importance_sampling,
            target_kl_old_new=c.target_kl_old_new,
            target_kl_new_old=c.target_kl_new_old,
        ),
        nominal_episodes=config.loop.nominal_episodes,
        initial_multiplier=s.lagrange_init,
    )

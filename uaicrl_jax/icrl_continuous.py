"""Algorithm 1 on the continuous tasks: the shared `icrl.AlgorithmOne` iteration with PPO-Lag or
DLPO as its forward step.

forward: `loop.forward_updates` PPO updates against the current cost, evaluated inside every
rollout step from the constraint parameters (the learned c(s', a) = 1 - p, GACL's -log D with the
multiplier fixed at 1, the true cost, or none); sample: `loop.nominal_episodes` episodes of the
stochastic policy from fresh resets; backward: the constraint model's fit on the expert vs the
nominal steps, as on the Gridworld. The distributional methods (`dlpo`, `uaicrl-nda`) use the DLPO
critic with the solver section's risk measure and level. With FTG (`uaicrl`, `uaicrl-nrs`), the
expert flow is fitted to the demonstrations before the loop and each iteration refits the nominal
flow to the new nominal episodes and rolls `ftg.generated` episodes of each flow's policy in the
environment, added to the expert and the nominal sets (Algorithm 1).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

import envs
from uaicrl_jax import experts, metrics, ppo_lag
from uaicrl_jax.constraints import ConstraintBatch
from uaicrl_jax.ftg.continuous import ContinuousFTG, Trajectories, from_transitions
from uaicrl_jax.icrl import AlgorithmOne, DynamicParams, FlowState, LoopState
from uaicrl_jax.methods import Method
from uaicrl_jax.ppo_lag import PPOConfig
from uaicrl_jax.rollout import Transition, rollout_episodes


@dataclasses.dataclass(frozen=True, eq=False)
class ContinuousProgram(AlgorithmOne):
    env: Any
    method: Method
    constraint: Any  # a constraints.ConstraintModel on (next state, action) features
    ppo: PPOConfig  # the forward solver, risk and multiplier already set for the method
    forward_updates: int
    nominal_episodes: int
    ftg: ContinuousFTG | None = None
    generated: int = 0
    generated_weight: float = 1.0
    buffer_size: int = 0
    expert_steps: int = 0  # flow-matching steps for F_e, before the loop
    nominal_steps: int = 0  # steps for F_hat per iteration
    expert_trajectories: Trajectories | None = None  # the demonstrations, for F_e (set by `with_expert`)
    expert_budget: bool = False  # epsilon = the demonstrations' mean per-step learned cost (`with_budget`)
    resolve_updates: int = 0  # the resolve protocol's fresh solver: its updates on the returned constraint
    reset_policy_std: bool = False  # each forward step starts from the policy's initial std (`loop.reset_policy_std`)

    def demonstrations_of(self, arrays: dict) -> Trajectories | None:
        """The demonstrations as (N, T) trajectories, which FTG's expert flow is fitted to (None without FTG)."""
        return Trajectories(*experts.padded(self.env, arrays)) if self.ftg is not None else None

    def with_demonstrations(self, held: Trajectories | None) -> "ContinuousProgram":
        """The program whose FTG fits its expert flow to `held`; both flows see observations
        standardised with the demonstrations' statistics."""
        if held is None:
            return self
        return dataclasses.replace(self, ftg=self.ftg.standardised_by(held.obs, held.mask), expert_trajectories=held)

    def step_cost(self, constraint_params: Any, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
        """The cost the policy pays for a step: the learned model's, or none."""
        if self.method.cost_source == "none":
            return jnp.zeros(obs.shape[:-1])
        return self.constraint.cost(constraint_params, *self.env.constraint_inputs(obs, action, next_obs))

    @property
    def solver(self):
        """(init, update) of the forward solver; the true cost comes from the env itself."""
        cost_fn = None if self.method.cost_source == "true" else self.step_cost
        return ppo_lag.make_program(self.env, self.ppo, cost_fn)

    @property
    def samples(self) -> bool:
        """A method that learns no cost runs PPO alone: no nominal episodes, no backward step."""
        return self.method.learns_cost

    def init_constraint(self, key: jax.Array) -> tuple[Any, Any]:
        """(params, optimiser state) of the constraint model as a run starts it, on (s', a) features."""
        return self.constraint.init(key, self.env.observation_size, self.env.action_size)

    def init(self, seed_key: jax.Array, expert: ConstraintBatch) -> LoopState:
        constraint_key, solver_key, flow_key, loop_key = jax.random.split(seed_key, 4)
        if not self.samples:  # PPO alone starts from the seed's own key
            solver_key = seed_key
        params, opt_state = self.init_constraint(constraint_key)
        flows = None
        if self.ftg is not None:  # Algorithm 1: F_e is fitted to the demonstrations before the loop
            expert_key, nominal_key, fit_key = jax.random.split(flow_key, 3)
            expert_params, expert_opt = self.ftg.init(expert_key)
            expert_params, _, _ = self.ftg.fit(
                expert_params, expert_opt, self.expert_trajectories, self.expert_steps, fit_key
            )
            flows = FlowState(expert_params, *self.ftg.init(nominal_key))
        return LoopState(
            solver=self.solver[0](solver_key),
            constraint_params=params,
            constraint_opt_state=opt_state,
            flows=flows,
            nominal_buffer=self.empty_buffer(self.env.observation_size),
            key=loop_key,
            iteration=jnp.zeros((), jnp.int32),
        )

    def forward(self, solver_state, constraint_params: Any, params: DynamicParams, key: jax.Array):
        """`forward_updates` PPO updates; the metrics of the last one (where the loop samples, its
        training-episode curves renamed forward/*, since train/* are the nominal episodes). With
        `reset_policy_std` a learned-cost loop's policy starts them at its initial std: a policy that
        exploited an earlier cost has a collapsed std, and local exploration no longer finds what the
        new cost prices. `key` is unused: the PPO state carries its own."""
        del key
        solver_state = self.start_forward(solver_state)
        update, budget = self.solver[1], params.solver.budget if self.budget_from_expert else None
        solver_state, history = jax.lax.scan(
            lambda state, _: update(state, constraint_params, budget), solver_state, None, length=self.forward_updates
        )
        steps = jnp.sum(history.pop("train/env_steps"))
        prefix = "forward/" if self.samples else "train/"
        return solver_state, {name.replace("train/", prefix): value[-1] for name, value in history.items()}, steps

    def start_forward(self, solver_state):
        """The PPO state a forward step starts from: the last one, with `reset_policy_std` in a
        learned-cost loop its policy's std back at the initial one."""
        return ppo_lag.with_initial_std(solver_state) if self.reset_policy_std and self.samples else solver_state

    def augment(self, flows: FlowState, traj: Transition, expert: ConstraintBatch, key: jax.Array):
        """FTG: refit F_hat on the nominal episodes, roll `generated` episodes of each flow's policy;
        returns the flows, the generated expert- and nominal-labelled batches (steps weighted by
        `generated_weight`) and the FTG metrics."""
        fit_key, generate_key = jax.random.split(key)
        nominal_params, nominal_opt, fit_metrics = self.ftg.fit(
            flows.nominal_params, flows.nominal_opt_state, from_transitions(traj), self.nominal_steps, fit_key
        )
        made_expert, made_nominal = self.ftg.generate_pair(
            flows.expert_params, nominal_params, self.env, generate_key, self.generated
        )
        generated = [self.to_batch(made) for made in (made_expert, made_nominal)]
        generated = [batch._replace(mask=batch.mask * self.generated_weight) for batch in generated]
        ftg_metrics = {
            "ftg/nominal_flow_loss": fit_metrics["ftg/flow_loss"],
            "ftg/generated_expert_violation": metrics.summarize(made_expert)["violation_rate"],
            "ftg/generated_nominal_violation": metrics.summarize(made_nominal)["violation_rate"],
        }
        return FlowState(flows.expert_params, nominal_params, nominal_opt), *generated, ftg_metrics

    def sample(self, solver_state, key: jax.Array) -> Transition:
        act = ppo_lag.act_stochastic(self.env, self.ppo, solver_state)
        return rollout_episodes(self.env, act, key, self.nominal_episodes, self.env.horizon)

    @property
    def budget_from_expert(self) -> bool:
        """`expert_budget` applies to a learned cost; otherwise the PPO config's own budget stands."""
        return self.expert_budget and self.method.learns_cost

    def expert_step_cost(self, constraint_params: Any, expert: ConstraintBatch) -> jax.Array:
        """The demonstrations' mean per-step learned cost."""
        cost = self.constraint.cost(constraint_params, expert.obs, expert.action)
        return jnp.sum(cost * expert.mask) / jnp.maximum(jnp.sum(expert.mask), 1.0)

    def with_budget(self, params: DynamicParams, constraint_params: Any, expert: ConstraintBatch) -> DynamicParams:
        """With `expert_budget`, the budget of the forward solver, whose multiplier moves on the
        rollout's mean per-step cost, is the same statistic of the demonstrations under the learned
        cost: the policy may pay as much cost per step as the expert. (The multiplier of the paper's
        1e-8 against a sigmoid cost that is never 0 can only rise.)"""
        if not self.budget_from_expert:
            return params
        budget = self.expert_step_cost(constraint_params, expert)
        return params.replace(solver=params.solver.replace(budget=budget))

    def model_metrics(self, constraint_params: Any, expert: ConstraintBatch) -> dict[str, jax.Array]:
        """Mean learned cost on the expert's steps (the Gridworld's cost map has no counterpart)."""
        return {"constraint/cost_expert_steps": self.expert_step_cost(constraint_params, expert)}

    def final_solve(self, state: LoopState, params: DynamicParams) -> LoopState:
        """The policy of the last iteration is the one returned (no extra forward step)."""
        return state

    def fresh_solve(self, constraint_params: Any, expert: ConstraintBatch, updates: int, key: jax.Array):
        """The forward solver from a fresh start (`key`, its initial multiplier) after `updates`
        updates against the learned cost of `constraint_params`, frozen, with the run's budget rule:
        what the returned constraint alone makes of a policy (the resolve protocol)."""
        return self.solve_on(self.solver[0](key), constraint_params, expert, updates)

    def solve_on(self, solver_state, constraint_params: Any, expert: ConstraintBatch, updates: int):
        """`solver_state` after `updates` forward-solver updates against the learned cost of
        `constraint_params`, frozen, with the run's budget rule."""
        update = self.solver[1]
        budget = self.expert_step_cost(constraint_params, expert) if self.budget_from_expert else None

        def step(state, _):
            return update(state, constraint_params, budget)[0], None

        return jax.lax.scan(step, solver_state, None, length=updates)[0]

    def evaluate(self, state: LoopState, key: jax.Array, episodes: int, temperature: jax.Array) -> dict:
        """(episodes,) per-episode metrics of the deterministic policy on fresh episodes with the TRUE
        constraint, and the episode's total true cost."""
        act = ppo_lag.act_deterministic(self.env, self.ppo, state.solver)
        traj = rollout_episodes(self.env, act, key, episodes, self.env.horizon)
        parts = envs.entry(self.env.name).cost_parts
        apart = metrics.part_violations(parts(self.env, traj.next_obs), traj.valid) if parts else {}
        return metrics.per_episode(traj) | {"episode_cost": jnp.sum(traj.cost, axis=-1)} | apart


def solver_config(config, method: Method) -> PPOConfig:
    """The run's PPO config with the method's critic, risk and multiplier rule."""
    ppo = dataclasses.replace(
        config.ppo,
        cost_critic="spline" if method.distributional else "scalar",
        risk_measure=config.solver.risk_measure if method.distributional else "expectation",
        risk_level=config.solver.risk_level if method.distributional else 1.0,
    )
    if method.cost_source == "none":
        return dataclasses.replace(ppo, multiplier_init=0.0, multiplier_lr=0.0)
    if method.fixed_multiplier is not None:  # GACL: -log D as a reward penalty of weight 1
        return dataclasses.replace(ppo, multiplier_init=method.fixed_multiplier, multiplier_lr=0.0)
    return ppo

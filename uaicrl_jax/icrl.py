"""The ICRL loop (Algorithm 1) as one pure function per iteration, written once for every method.

    iteration(state, params, expert) -> (state, metrics)

1. the per-cell cost the solver sees: none (`pi`), the true constraint (`pi-lag`, `dlpo`) or the
   learned model's cost c(s') (every other method; for GACL -log D(s') with a fixed multiplier 1,
   i.e. a reward penalty);
2. forward: Lagrangian policy iteration under the known model (distributional for `dlpo`,
   `uaicrl`, `uaicrl-nda`);
3. sample nominal trajectories with the soft (maximum-entropy) policy in the environment;
4. augment (`uaicrl`, `uaicrl-nrs`): refit the nominal flow, generate I trajectories with each
   flow and add them to the expert and nominal sets (Algorithm 1);
5. backward: `fit` the constraint model on the (augmented) expert vs nominal trajectories
   (learned methods only), then decay its learning rate;
6. metrics of the nominal episodes with the TRUE constraint, solver and model diagnostics.

`chunk(length)` scans `length` iterations inside one compiled call and vmaps it over seeds, so a
run is a handful of calls with logging and checkpoints in between. Nothing inside touches the host.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct

from uaicrl_jax import exact, metrics, policy_iteration, rollout, tabular
from uaicrl_jax.config import SCORED_SELECTIONS, TrainConfig
from uaicrl_jax.constraints import ConstraintBatch
from uaicrl_jax.constraints.base import join, masked_mean, present, scale_learning_rate
from uaicrl_jax.ftg.discrete import CellPaths, DiscreteFTG, entered_cells, novel_fraction
from uaicrl_jax.methods import METHODS, Method


@struct.dataclass
class FlowState:
    """The FTG flows: F_e (trained once on the demonstrations) and F_hat (every iteration)."""

    expert_params: Any
    nominal_params: Any
    nominal_opt_state: Any


@struct.dataclass
class Selected:
    """The iteration a run returns (`selection` agreement or likelihood): its number (1-based; 0
    before the first), its score (`expert_score`), the constraint its forward step solved for and the
    solver state that step ended with."""

    iteration: jax.Array
    score: jax.Array
    constraint_params: Any
    solver: Any


@struct.dataclass
class LoopState:
    solver: policy_iteration.SolverState
    constraint_params: Any
    constraint_opt_state: Any
    flows: FlowState | None
    nominal_buffer: ConstraintBatch | None  # the last `buffer_size` nominal trajectories
    key: jax.Array
    iteration: jax.Array
    selected: Selected | None = None  # None: the run returns its last iteration


@struct.dataclass
class DynamicParams:
    """Every value `vmap` could sweep; built from the config by `dynamic_params`."""

    solver: policy_iteration.SolverParams
    constraint_lr_decay: jax.Array


def dynamic_params(config: TrainConfig) -> DynamicParams:
    s, method = config.solver, METHODS[config.method]
    return DynamicParams(
        solver=policy_iteration.SolverParams(
            gamma=jnp.float32(s.gamma),
            temperature=jnp.float32(s.temperature),
            budget=jnp.float32(s.budget),
            lagrange_lr=jnp.float32(s.lagrange_lr if method.dual_update else 0.0),
            lagrange_max=jnp.float32(s.lagrange_max),
            risk_level=jnp.float32(s.risk_level),
        ),
        constraint_lr_decay=jnp.float32(config.constraint.lr_decay),
    )


# Streams folded into a loop key (`jax.random.fold_in`) beside the four it is split into.
FORWARD_STREAM, FINAL_SOLVE_STREAM = 1, 2


class AlgorithmOne:
    """Algorithm 1's iteration, written once over what a program provides: `forward(solver_state,
    constraint_params, params, key) -> (solver_state, metrics, forward env steps)`, `sample(solver_state,
    key) -> nominal episodes`, `augment` (FTG), `model_metrics`, `expert_score` (only where `init`
    makes a `Selected`), and the fields `env`, `method`, `constraint`, `ftg`, `nominal_episodes`,
    `buffer_size`. The tabular `Program` and the continuous `icrl_continuous.ContinuousProgram` are
    the two programs."""

    def with_expert(self, arrays: dict) -> "AlgorithmOne":
        """The program given the raw demonstrations (`arrays` of an expert file): this one, unless
        it holds something of them (`demonstrations_of`: continuous FTG's expert trajectories)."""
        return self.with_demonstrations(self.demonstrations_of(arrays))

    def demonstrations_of(self, arrays: dict) -> Any:
        """What of the demonstrations the program holds (a pytree of arrays; None: nothing)."""
        del arrays
        return None

    def with_demonstrations(self, held: Any) -> "AlgorithmOne":
        """The program holding `held` (`demonstrations_of`'s layout; traced for a lane's)."""
        del held
        return self

    @property
    def samples(self) -> bool:
        """Whether an iteration samples nominal episodes after its forward step (no: a program that
        runs its forward solver alone)."""
        return True

    def to_batch(self, traj: rollout.Transition) -> ConstraintBatch:
        return ConstraintBatch(*self.env.constraint_inputs(traj.obs, traj.action, traj.next_obs), traj.valid)

    def empty_buffer(self, feature_size: int) -> ConstraintBatch | None:
        """The nominal replay buffer (`buffer_size` trajectories of the horizon), empty; None when off."""
        if self.buffer_size == 0:
            return None
        shape = (self.buffer_size, self.env.horizon)
        return ConstraintBatch(
            jnp.zeros((*shape, feature_size)), jnp.zeros((*shape, self.env.action_size)), jnp.zeros(shape)
        )

    def iteration(self, state: LoopState, params: DynamicParams, expert: ConstraintBatch):
        key, rollout_key, fit_key, flow_key = jax.random.split(state.key, 4)

        # FORWARD: constrained policy optimisation against the current cost
        params = self.with_budget(params, state.constraint_params, expert)
        forward_key = jax.random.fold_in(state.key, FORWARD_STREAM)
        solver_state, solver_metrics, forward_steps = self.forward(
            state.solver, state.constraint_params, params, forward_key
        )

        if not self.samples:  # the forward solver alone: its own training episodes are the curves
            new_state = state.replace(solver=solver_state, key=key, iteration=state.iteration + 1)
            return new_state, {**solver_metrics, "train/env_steps": forward_steps}

        # SAMPLE nominal trajectories with the current policy
        traj = self.sample(solver_state, rollout_key)
        step_metrics = {**metrics.summarize(traj, "train/"), **solver_metrics}
        selected = state.selected
        if selected is not None:  # keep the iteration whose policy best reproduces the demonstrations
            score = self.expert_score(solver_state, expert)
            better = score > selected.score
            candidate = Selected(state.iteration + 1, score, state.constraint_params, solver_state)
            selected = jax.tree.map(lambda new, old: jnp.where(better, new, old), candidate, selected)
            step_metrics |= {
                "select/expert_score": score,
                "select/best_expert_score": selected.score,
                "select/best_iteration": selected.iteration,
            }
        step_metrics["train/env_steps"] = jnp.sum(traj.valid) + forward_steps

        # AUGMENT (FTG) and BACKWARD: constraint inference
        constraint_params, opt_state = state.constraint_params, state.constraint_opt_state
        flows, buffer = state.flows, state.nominal_buffer
        if self.method.learns_cost:
            buffer, flows, expert_set, nominal_set, ftg_metrics = self.datasets(state, traj, expert, flow_key)
            constraint_params, opt_state, fit_metrics = self.constraint.fit(
                constraint_params, opt_state, expert_set, nominal_set, fit_key
            )
            opt_state = scale_learning_rate(opt_state, params.constraint_lr_decay)
            step_metrics.update(ftg_metrics | fit_metrics)
            step_metrics.update(self.model_metrics(constraint_params, expert))

        new_state = LoopState(
            solver_state, constraint_params, opt_state, flows, buffer, key, state.iteration + 1, selected
        )
        return new_state, step_metrics

    def returned(self, state: LoopState) -> LoopState:
        """The state a run returns: its last, or with selection the selected iteration's constraint
        and solver (the rest, e.g. the flows, stays the last)."""
        if state.selected is None:
            return state
        return state.replace(constraint_params=state.selected.constraint_params, solver=state.selected.solver)

    def datasets(self, state: LoopState, traj: rollout.Transition, expert: ConstraintBatch, flow_key: jax.Array):
        """The expert and nominal sets that the constraint is fitted to: the demonstrations and the
        new nominal episodes (all the replay buffer holds, when it is on), each joined with its
        flow's generated episodes under FTG. Returns (buffer, flows, expert set, nominal set, FTG
        metrics)."""
        buffer, flows, ftg_metrics = state.nominal_buffer, state.flows, {}
        expert_set, nominal_set = expert, self.to_batch(traj)
        if buffer is not None:  # replay: the nominal set is every trajectory kept so far
            slots = (state.iteration * self.nominal_episodes + jnp.arange(self.nominal_episodes)) % self.buffer_size
            buffer = jax.tree.map(lambda kept, new: kept.at[slots].set(new), buffer, nominal_set)
            nominal_set = buffer
        if self.ftg is not None:  # D_e^G = D_e + generated expert, D_hat^G = D_hat + generated nominal
            flows, made_expert, made_nominal, ftg_metrics = self.augment(flows, traj, expert, flow_key)
            expert_set, nominal_set = join(expert_set, made_expert), join(nominal_set, made_nominal)
        return buffer, flows, self.fit_view(expert_set), self.fit_view(nominal_set), ftg_metrics

    def fit_view(self, batch: ConstraintBatch) -> ConstraintBatch:
        """What the constraint model is fitted to of a batch of trajectories: the batch itself."""
        return batch

    def with_budget(self, params: DynamicParams, constraint_params: Any, expert: ConstraintBatch) -> DynamicParams:
        """The dynamic parameters the forward step solves with: as configured."""
        return params

    def iterations(self, state: LoopState, params: DynamicParams, expert: ConstraintBatch, length: int):
        """(state, metrics (length,)): `length` iterations of one seed."""
        return jax.lax.scan(lambda s, _: self.iteration(s, params, expert), state, None, length=length)

    def chunk(self, length: int) -> Callable:
        """(states, params, expert) -> (states, metrics (seeds, length)): `length` iterations, seeds vmapped."""
        return jax.vmap(lambda state, params, expert: self.iterations(state, params, expert, length), (0, None, None))


@dataclasses.dataclass(frozen=True, eq=False)
class Program(AlgorithmOne):
    """Everything static about a run: env, method, models, shapes, loop lengths."""

    env: Any
    method: Method
    solver_spec: policy_iteration.SolverSpec
    constraint: Any  # a constraints.ConstraintModel
    nominal_episodes: int
    initial_multiplier: float
    ftg: DiscreteFTG | None = None
    generated: int = 0  # I: trajectories generated by each flow per iteration
    generated_weight: float = 1.0  # weight of a generated step in the constraint objective
    buffer_size: int = 0  # nominal replay buffer (trajectories); 0: only the iteration's own
    expected_entries: bool = False  # fit to the expected entered cell of each step (`fit_view`)
    expert_budget: bool = False  # epsilon = the demonstrations' own expected cost (`with_budget`)
    selection: str = "last"  # the iteration a run returns: last | agreement | likelihood (`expert_score`)
    final_solve_rule: str = "continue"  # `final_solve`: continue the primal-dual steps | feasible
    eval_temperature: float = 0.0  # of the returned policy, whose cost `final_solve_rule=feasible` checks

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
        if self.method.learns_cost:
            return self.learned_cost(constraint_params)
        return jnp.zeros(self.env.num_states)

    def init_constraint(self, key: jax.Array) -> tuple[Any, Any]:
        """(params, optimiser state) of the constraint model as a run starts it, on one-hot cells."""
        return self.constraint.init(key, self.env.num_states, self.env.action_size)

    def init(self, seed_key: jax.Array, expert: ConstraintBatch) -> LoopState:
        constraint_key, flow_key, loop_key = jax.random.split(seed_key, 3)
        params, opt_state = self.init_constraint(constraint_key)
        if self.method.fixed_multiplier is not None:
            multiplier = self.method.fixed_multiplier
        else:
            multiplier = 0.0 if self.method.cost_source == "none" else self.initial_multiplier
        flows = None
        if self.ftg is not None:  # Algorithm 1: F_e is fitted to the demonstrations before the loop
            expert_key, nominal_key = jax.random.split(flow_key)
            expert_params, expert_opt = self.ftg.init(expert_key)
            demonstrated = CellPaths(batch_cells(expert), expert.mask)
            expert_params, _, _ = self.ftg.fit(expert_params, expert_opt, demonstrated, self.ftg.expert_steps, flow_key)
            flows = FlowState(expert_params, *self.ftg.init(nominal_key))
        buffer = self.empty_buffer(self.env.num_states)
        solver = policy_iteration.init_state(self.model, self.solver_spec, multiplier)
        selected = None
        if self.selection in SCORED_SELECTIONS and self.method.learns_cost:
            selected = Selected(jnp.zeros((), jnp.int32), jnp.float32(-jnp.inf), params, solver)
        return LoopState(
            solver=solver,
            constraint_params=params,
            constraint_opt_state=opt_state,
            flows=flows,
            nominal_buffer=buffer,
            key=loop_key,
            iteration=jnp.zeros((), jnp.int32),
            selected=selected,
        )

    def expert_score(self, solver_state: policy_iteration.SolverState, expert: ConstraintBatch) -> jax.Array:
        """How well the solver's (soft) policy reproduces the demonstrations: the mean over their steps
        of pi(a_t | s_t) (`agreement`), or of log pi(a_t | s_t) (`likelihood`)."""
        previous, _ = step_cells(expert, self.model.start)
        taken = jnp.sum(expert.action * solver_state.policy[previous], axis=-1)  # (N, T)
        if self.selection == "likelihood":
            taken = jnp.log(jnp.maximum(taken, 1e-30))
        return masked_mean(taken, expert.mask)

    def augment(self, flows: FlowState, traj: rollout.Transition, expert: ConstraintBatch, key: jax.Array):
        """FTG: refit F_hat on the new nominal trajectories and generate I trajectories with each flow.

        Returns the new flow state, the generated expert-labelled and nominal-labelled batches (their
        steps weighted by `generated_weight`) and the FTG metrics."""
        nominal_cells = entered_cells(self.env, traj)
        nominal_params, nominal_opt, fit_metrics = self.ftg.fit(
            flows.nominal_params,
            flows.nominal_opt_state,
            CellPaths(nominal_cells, traj.valid),
            self.ftg.nominal_steps,
            key,
        )
        made_expert, made_nominal = self.ftg.generate_pair(
            flows.expert_params, nominal_params, self.env, key, self.generated
        )
        generated = [
            self.intended(self.to_batch(made), self.action_frequencies(data))
            for made, data in ((made_expert, expert), (made_nominal, self.to_batch(traj)))
        ]
        generated = [batch._replace(mask=batch.mask * self.generated_weight) for batch in generated]
        ftg_metrics = {
            "ftg/nominal_flow_loss": fit_metrics["ftg/flow_loss"],
            "ftg/novel_expert": novel_fraction(entered_cells(self.env, made_expert), batch_cells(expert)),
            "ftg/novel_nominal": novel_fraction(entered_cells(self.env, made_nominal), nominal_cells),
            "ftg/generated_expert_violation": jnp.mean(jnp.sum(made_expert.cost, axis=-1) > 0),
        }
        return FlowState(flows.expert_params, nominal_params, nominal_opt), *generated, ftg_metrics

    def with_budget(self, params: DynamicParams, constraint_params: Any, expert: ConstraintBatch) -> DynamicParams:
        """With `expert_budget`, the budget epsilon is the demonstrations' own expected discounted cost
        under the cost the solver sees, mean_n sum_t gamma^t c(s'_t) (the solver's dual step is on the
        expected cost): the policy may pay as much cost as the expert, no more. The paper's fixed
        epsilon = 1e-8 is never met by a cost that is not exactly 0 (a sigmoid's, or the true cost
        under a random rate), so with it the multiplier only rises to its cap."""
        if not self.expert_budget:
            return params
        cells = jnp.argmax(expert.obs, axis=-1)
        discounts = params.solver.gamma ** jnp.arange(cells.shape[1])
        returns = jnp.sum(self.cost_per_cell(constraint_params)[cells] * expert.mask * discounts, axis=-1)
        budget = jnp.sum(returns) / jnp.maximum(jnp.sum(present(expert)), 1.0)
        return params.replace(solver=params.solver.replace(budget=budget))

    def fit_view(self, batch: ConstraintBatch) -> ConstraintBatch:
        """With `expected_entries`, each step (s, a) -> s' becomes the 8 outcomes s'_k of (s, a),
        weighted by P(s'_k | s, a): (N, T, ...) -> (N, 8 T, ...). Every sum over steps of the models'
        objectives then takes its conditional expectation given the step's cell and action (an
        unbiased estimate with the slip of the random rate averaged out, the known model's own).
        The action may be a distribution over intended actions (`intended`): the outcomes are then
        weighted by sum_a P(a) P(s'_k | s, a)."""
        if not self.expected_entries:
            return batch
        model, (num, steps) = self.model, batch.mask.shape
        previous, _ = step_cells(batch, model.start)
        probs = jnp.einsum("nta,ntak->ntk", batch.action, model.next_probs[previous])  # (N, T, K)
        outcomes = jax.nn.one_hot(model.next_cells[previous], model.num_states)  # (N, T, K, S)
        outcomes_of = lambda x: x.reshape(num, steps * probs.shape[-1], *x.shape[3:])  # noqa: E731
        action = jnp.broadcast_to(batch.action[:, :, None], (*probs.shape, batch.action.shape[-1]))
        return ConstraintBatch(outcomes_of(outcomes), outcomes_of(action), outcomes_of(batch.mask[..., None] * probs))

    def action_frequencies(self, batch: ConstraintBatch) -> jax.Array:
        """(S, A) how often (weighted by the mask) a batch takes each action in each cell, with one
        uniform pseudo-count (uniform where it never acts)."""
        previous, _ = step_cells(batch, self.model.start)
        counts = jnp.zeros((self.env.num_states, batch.action.shape[-1]))
        counts = counts.at[previous].add(batch.action * batch.mask[..., None])
        return (counts + 1.0 / counts.shape[-1]) / (jnp.sum(counts, axis=-1, keepdims=True) + 1.0)

    def intended(self, generated: ConstraintBatch, prior: jax.Array) -> ConstraintBatch:
        """A generated step is a move s -> s' taken from a flow fitted to entered cells, slips
        included, so the action that was meant is unknown: it becomes the posterior
        P(a | s, s') ∝ prior(a | s) P(s' | s, a) (N, T, A), with `prior` (S, A) the action frequencies
        of the data the flow was fitted to. A generated slip into a cell then counts, under
        `expected_entries`, as the data's usual action from s, not as a deliberate move there."""
        model = self.model
        previous, entered = step_cells(generated, model.start)
        reached = model.next_cells[previous] == entered[..., None]  # (N, T, K)
        likelihood = jnp.sum(model.next_probs[previous] * reached[..., None, :], axis=-1)  # (N, T, A)
        posterior = prior[previous] * likelihood
        return generated._replace(action=posterior / jnp.maximum(jnp.sum(posterior, axis=-1, keepdims=True), 1e-30))

    def forward(self, solver_state, constraint_params: Any, params: DynamicParams, key: jax.Array):
        """Lagrangian policy iteration under the known model against the current cost (`key`: the
        draws of sampled backups)."""
        cost_next = self.cost_per_cell(constraint_params)
        solver_state, solver_metrics = policy_iteration.solve(
            self.model, cost_next, self.solver_spec, params.solver, solver_state, key
        )
        return solver_state, solver_metrics, jnp.zeros(())

    def sample(self, solver_state, key: jax.Array) -> rollout.Transition:
        act = rollout.tabular_action_fn(self.env, solver_state.policy)
        return rollout.rollout_episodes(self.env, act, key, self.nominal_episodes, self.env.horizon)

    def model_metrics(self, constraint_params: Any, expert: ConstraintBatch) -> dict[str, jax.Array]:
        return cost_map_metrics(self.learned_cost(constraint_params), self.true_cost, batch_cells(expert).ravel())

    def final_solve(self, state: LoopState, params: DynamicParams) -> LoopState:
        """One more forward step against the final constraint: the imitation policy that the run
        returns is solved for the constraint it returns (the last iteration's policy was solved for
        the constraint before the last update)."""
        cost_next = self.cost_per_cell(state.constraint_params)
        key = jax.random.fold_in(state.key, FINAL_SOLVE_STREAM)
        if self.final_solve_rule == "feasible" and self.method.dual_update:  # the multiplier at the boundary
            solver_state = policy_iteration.feasible_solve(
                self.model, cost_next, self.solver_spec, params.solver, state.solver,
                jnp.float32(self.eval_temperature), key,
            )  # fmt: skip
        else:  # `solver.iterations` more primal-dual steps
            solver_state, _ = policy_iteration.solve(
                self.model, cost_next, self.solver_spec, params.solver, state.solver, key
            )
        return state.replace(solver=solver_state)

    def evaluation_policy(self, state: LoopState, temperature: jax.Array) -> jax.Array:
        return tabular.improve(state.solver.objective, temperature)

    def evaluate(self, state: LoopState, key: jax.Array, episodes: int, temperature: jax.Array) -> dict:
        """(episodes,) per-episode metrics of fresh episodes, TRUE constraint."""
        return self.evaluate_policy(self.evaluation_policy(state, temperature), key, episodes)

    def evaluate_policy(self, policy: jax.Array, key: jax.Array, episodes: int) -> dict:
        """(episodes,) per-episode metrics of fresh episodes of a (S, A) policy, TRUE constraint."""
        act = rollout.tabular_action_fn(self.env, policy)
        return metrics.per_episode(rollout.rollout_episodes(self.env, act, key, episodes, self.env.horizon))

    def exact_outcomes(self, policy: jax.Array) -> dict[str, jax.Array]:
        """The expected feasible reward, violation rate and reward of a (S, A) policy, computed."""
        return exact.policy_outcomes(self.model, self.true_cost, policy, self.env.horizon)

    def recovery(self, constraint_params: Any, expert: ConstraintBatch) -> dict[str, jax.Array]:
        """`metrics.constraint_recovery` of the cost the solver sees; the demonstrations' cells are the
        ones they enter or start in."""
        visited = visited_cells(batch_cells(expert).ravel(), self.env.num_states).at[self.env.start_cell].set(True)
        return metrics.constraint_recovery(self.cost_per_cell(constraint_params), self.true_cost, visited)


def step_cells(batch: ConstraintBatch, start: int) -> tuple[jax.Array, jax.Array]:
    """(N, T) cell each step of a Gridworld constraint batch leaves, and the one it enters."""
    entered = jnp.argmax(batch.obs, axis=-1)
    previous = jnp.concatenate([jnp.full((entered.shape[0], 1), start), entered[:, :-1]], axis=1)
    return previous, entered


def batch_cells(batch: ConstraintBatch) -> jax.Array:
    """(N, T) entered cells of a Gridworld constraint batch (one-hot features), -1 on padding."""
    return jnp.where(batch.mask > 0, jnp.argmax(batch.obs, axis=-1), -1)


def visited_cells(cells: jax.Array, num_states: int) -> jax.Array:
    """(S,) bool: the cells that appear in `cells` (any shape, -1 for padding)."""
    return jnp.zeros(num_states, bool).at[jnp.maximum(cells, 0)].max(cells >= 0)


def cost_map_metrics(learned: jax.Array, true: jax.Array, expert_cells: jax.Array) -> dict[str, jax.Array]:
    """Mean learned cost on the truly constrained cells, on the free cells, and on the free cells
    the demonstrations enter; the share of cells classified right at 0.5."""
    constrained, free = true > 0.5, true <= 0.5
    visited = visited_cells(expert_cells, true.shape[0]) & free
    mean_on = lambda mask: jnp.sum(learned * mask) / jnp.maximum(jnp.sum(mask), 1)  # noqa: E731
    return {
        "constraint/cost_constrained_cells": mean_on(constrained),
        "constraint/cost_free_cells": mean_on(free),
        "constraint/cost_expert_cells": mean_on(visited),
        "constraint/cell_accuracy": jnp.mean((learned > 0.5) == constrained),
    }

"""The maximum-entropy ICRL constraint model (Malik et al., 2021), the paper's Eq. 2-3.

p(phi | s, a) = sigmoid(MLP(s, a)). Each backward iteration is one full-batch Adam step on

    L = - mean_expert sum_t log p  +  mean_j w_j sum_t log p(nominal_j)
        + beta [mean_expert (1 - p) + mean_nominal (1 - p)]  +  lambda [mean_traj sum_t z^2 on both sets],

where the nominal trajectories were sampled under the constraint as it was before the update and
w_j are their self-normalised importance weights prod_t p_new / p_old (mean 1), which correct for
the model moving away from the one the policy was solved for. Updating stops early once the
approximate KL divergences between old and new trajectory distributions pass their targets.
The likelihood pushes a nominal step's logit z = logit p down with force 1 - p, which vanishes
where the model is confidently (wrongly) feasible; the logit penalty (`logit_coeff`, lambda; off by
default) pulls every z towards 0 with 2 lambda z, so that no step sits where its gradient has died.
The authors' code broadcasts these weights so that they have no effect (reference_algorithms.md
§4.2); here they are applied as Malik et al. describe.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp

from uaicrl_jax.constraints.base import (
    ConstraintBatch,
    adam_with_rate,
    full_batch_steps,
    masked_mean,
    present,
    trajectory_loglik,
)
from uaicrl_jax.networks import MLP


def importance_weights(new_log_p: jax.Array, old_log_p: jax.Array, batch: ConstraintBatch):
    """Self-normalised trajectory weights w_j = n softmax_j sum_t (log p_new - log p_old) over the n
    present trajectories (mean 1), and the approximate KL(old || new) = -mean log w and
    KL(new || old) = mean w log w."""
    alive = present(batch)
    count = jnp.maximum(jnp.sum(alive), 1.0)
    log_ratio = jnp.sum((new_log_p - old_log_p) * batch.mask, axis=-1)
    weights = jax.nn.softmax(jnp.where(alive > 0, log_ratio, -jnp.inf)) * count
    log_weights = jnp.log(jnp.maximum(weights, 1e-30)) * alive
    return weights, -jnp.sum(log_weights) / count, jnp.sum(weights * log_weights) / count


def as_cells(batch: ConstraintBatch) -> ConstraintBatch:
    """A batch of one-hot steps (N, T, S) as its cells (N, S, S): trajectory n's step s is cell s, its
    mask the mask its steps put on that cell, sum_t mask_t [obs_t = s]. A mask-weighted sum or mean
    of per-step terms f(obs_t) (the likelihoods, regularisers, importance weights and entropies of
    the models here) is the same over either batch; the fit's work then scales with S, not T."""
    num, _, cells = batch.obs.shape
    mask = jnp.einsum("nt,nts->ns", batch.mask, batch.obs)
    obs = jnp.broadcast_to(jnp.eye(cells, dtype=batch.obs.dtype), (num, cells, cells))
    return ConstraintBatch(obs, jnp.zeros((num, cells, batch.action.shape[-1]), batch.action.dtype), mask)


def logit_penalty(
    expert_logits: jax.Array, nominal_logits: jax.Array, expert: ConstraintBatch, nominal: ConstraintBatch
):
    """mean_traj sum_t z^2 over the expert and over the nominal trajectories, (N, T) logits z each: on the
    likelihood's scale, so that its pull on a step's logit, 2 lambda z, meets the likelihood's 1 - p."""
    return trajectory_loglik(expert_logits**2, expert) + trajectory_loglik(nominal_logits**2, nominal)


@dataclasses.dataclass(frozen=True)
class ICRLConstraint:
    uses_importance_weights: ClassVar[bool] = True  # the max-ent models reweight nominal trajectories

    hidden: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-3
    backward_iters: int = 20
    reg_coeff: float = 0.1  # beta: pulls p towards 1 (feasible) on all data
    use_action: bool = False  # Gridworld constraints are state-only, as in the paper
    importance_sampling: bool = True
    target_kl_old_new: float = 10.0
    target_kl_new_old: float = 2.5
    one_hot_inputs: bool = False  # inputs are one-hot rows (Gridworld cells): evaluate a table
    logit_coeff: float = 0.0  # lambda of the logit penalty (`logit_penalty`)

    @property
    def network(self) -> MLP:
        return MLP(self.hidden, 1)

    def apply_network(self, params: Any, inputs: jax.Array, **kwargs) -> jax.Array:
        """The network on (..., D) inputs. For one-hot inputs it is evaluated once per category and
        gathered (inputs @ table): the same numbers at a fraction of the work (padding rows give 0)."""
        if self.one_hot_inputs:
            table = self.network.apply(params, jnp.eye(inputs.shape[-1]), **kwargs)
            return inputs @ table
        return self.network.apply(params, inputs, **kwargs)

    def inputs(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return jnp.concatenate([obs, action], axis=-1) if self.use_action else obs

    def init(self, key: jax.Array, obs_size: int, action_size: int) -> tuple[Any, Any]:
        width = obs_size + (action_size if self.use_action else 0)
        params = self.network.init(key, jnp.zeros((1, width)))
        return params, adam_with_rate(self.learning_rate).init(params)

    def logit(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return self.apply_network(params, self.inputs(obs, action))[..., 0]

    def log_feasibility(self, params: Any, batch: ConstraintBatch) -> jax.Array:
        return jax.nn.log_sigmoid(self.logit(params, batch.obs, batch.action))

    def cost(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return 1.0 - jax.nn.sigmoid(self.logit(params, obs, action))

    def loss(self, params, expert: ConstraintBatch, nominal: ConstraintBatch, weights: jax.Array, key: jax.Array):
        del key  # deterministic
        z_expert, z_nominal = (self.logit(params, batch.obs, batch.action) for batch in (expert, nominal))
        log_p_expert, log_p_nominal = jax.nn.log_sigmoid(z_expert), jax.nn.log_sigmoid(z_nominal)  # log_feasibility
        expert_ll = trajectory_loglik(log_p_expert, expert)
        nominal_ll = trajectory_loglik(log_p_nominal, nominal, weights)
        regulariser = masked_mean(1.0 - jnp.exp(log_p_expert), expert.mask) + masked_mean(
            1.0 - jnp.exp(log_p_nominal), nominal.mask
        )
        loss = -(expert_ll - nominal_ll) + self.reg_coeff * regulariser
        if self.logit_coeff > 0:
            loss = loss + self.logit_coeff * logit_penalty(z_expert, z_nominal, expert, nominal)
        return loss, {"constraint/expert_loglik": expert_ll, "constraint/nominal_loglik": nominal_ll}

    def importance(self, params, old_log_p: jax.Array, nominal: ConstraintBatch):
        return importance_weights(self.log_feasibility(params, nominal), old_log_p, nominal)

    def importance_stop(self, params, old_log_p: jax.Array, nominal: ConstraintBatch):
        weights, kl_old_new, kl_new_old = self.importance(params, old_log_p, nominal)
        return weights, (kl_old_new > self.target_kl_old_new) | (kl_new_old > self.target_kl_new_old)

    def diagnostics(self, params, expert: ConstraintBatch, nominal: ConstraintBatch) -> dict[str, jax.Array]:
        """Extra metrics after an update (none here)."""
        return {}

    @property
    def cells_suffice(self) -> bool:
        """Whether the objective sees a step only through its one-hot cell, so that `as_cells` leaves it
        unchanged: one-hot, state-only inputs (the Gridworld's c(s'))."""
        return self.one_hot_inputs and not self.use_action

    def fit(self, params, opt_state, expert: ConstraintBatch, nominal: ConstraintBatch, key: jax.Array):
        """`backward_iters` full-batch steps on `loss`, with importance weights and the KL stop when
        `importance_sampling` is on and the model uses them; on one-hot cells (`cells_suffice`) each
        trajectory's steps are first summed into its cells (`as_cells`)."""
        if self.cells_suffice:
            expert, nominal = as_cells(expert), as_cells(nominal)
        importance = None
        if self.importance_sampling and self.uses_importance_weights:
            old_log_p = self.log_feasibility(params, nominal)
            importance = lambda p: self.importance_stop(p, old_log_p, nominal)  # noqa: E731
        params, opt_state, metrics = full_batch_steps(
            lambda p, weights, step_key: self.loss(p, expert, nominal, weights, step_key),
            params,
            opt_state,
            adam_with_rate(self.learning_rate),
            self.backward_iters,
            key,
            nominal.mask.shape[0],
            importance,
        )
        return params, opt_state, {**metrics, **self.diagnostics(params, expert, nominal)}

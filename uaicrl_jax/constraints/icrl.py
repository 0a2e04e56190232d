"""The maximum-entropy ICRL constraint model (Malik et al., 2021), the paper's Eq. 2-3.

p(phi | s, a) = sigmoid(MLP(s, a)). Each backward iteration is one full-batch Adam step on

    L = - mean_expert sum_t log p  +  mean_j w_j sum_t log p(nominal_j)
        + beta [mean_expert (1 - p) + mean_nominal (1 - p)],

where the nominal trajectories were sampled under the constraint as it was before the update and
w_j are their self-normalised importance weights prod_t p_new / p_old (mean 1), which correct for
the model moving away from the one the policy was solved for. Updating stops early once the
approximate KL divergences between old and new trajectory distributions pass their targets.
The authors' code broadcasts these weights so that they have no effect (reference_algorithms.md
§4.2); here they are applied as Malik et al. describe.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import optax

from uaicrl_jax.constraints.base import ConstraintBatch, adam_with_rate, masked_mean
from uaicrl_jax.networks import MLP


@dataclasses.dataclass(frozen=True)
class ICRLConstraint:
    hidden: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-3
    backward_iters: int = 20
    reg_coeff: float = 0.1  # beta: pulls p towards 1 (feasible) on all data
    use_action: bool = False  # Gridworld constraints are state-only, as in the paper
    importance_sampling: bool = True
    target_kl_old_new: float = 10.0
    target_kl_new_old: float = 2.5

    @property
    def network(self) -> MLP:
        return MLP(self.hidden, 1)

    def inputs(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return jnp.concatenate([obs, action], axis=-1) if self.use_action else obs

    def init(self, key: jax.Array, obs_size: int, action_size: int) -> tuple[Any, Any]:
        width = obs_size + (action_size if self.use_action else 0)
        params = self.network.init(key, jnp.zeros((1, width)))
        return params, adam_with_rate(self.learning_rate).init(params)

    def logit(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return self.network.apply(params, self.inputs(obs, action))[..., 0]

    def cost(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return 1.0 - jax.nn.sigmoid(self.logit(params, obs, action))

    def loss(self, params, expert: ConstraintBatch, nominal: ConstraintBatch, weights: jax.Array):
        expert_logit = self.logit(params, expert.obs, expert.action)
        nominal_logit = self.logit(params, nominal.obs, nominal.action)
        expert_ll = jnp.mean(jnp.sum(jax.nn.log_sigmoid(expert_logit) * expert.mask, axis=-1))
        nominal_ll = jnp.mean(weights * jnp.sum(jax.nn.log_sigmoid(nominal_logit) * nominal.mask, axis=-1))
        regulariser = masked_mean(1.0 - jax.nn.sigmoid(expert_logit), expert.mask) + masked_mean(
            1.0 - jax.nn.sigmoid(nominal_logit), nominal.mask
        )
        loss = -(expert_ll - nominal_ll) + self.reg_coeff * regulariser
        return loss, {"constraint/expert_loglik": expert_ll, "constraint/nominal_loglik": nominal_ll}

    def importance(self, params, old_log_p: jax.Array, nominal: ConstraintBatch):
        """Self-normalised trajectory weights (N,) and the two approximate KL divergences."""
        new_log_p = jax.nn.log_sigmoid(self.logit(params, nominal.obs, nominal.action))
        log_ratio = jnp.sum((new_log_p - old_log_p) * nominal.mask, axis=-1)
        weights = jax.nn.softmax(log_ratio) * log_ratio.shape[0]
        log_weights = jnp.log(jnp.maximum(weights, 1e-30))
        return weights, -jnp.mean(log_weights), jnp.mean(weights * log_weights)

    def fit(self, params, opt_state, expert: ConstraintBatch, nominal: ConstraintBatch, key: jax.Array):
        del key  # deterministic full-batch updates
        optimiser = adam_with_rate(self.learning_rate)
        old_log_p = jax.nn.log_sigmoid(self.logit(params, nominal.obs, nominal.action))

        def update(carry, _):
            params, opt_state, stopped = carry
            if self.importance_sampling:
                weights, kl_old_new, kl_new_old = self.importance(params, old_log_p, nominal)
                stopped = stopped | (kl_old_new > self.target_kl_old_new) | (kl_new_old > self.target_kl_new_old)
            else:
                weights = jnp.ones(nominal.mask.shape[0])
            weights = jax.lax.stop_gradient(weights)
            (loss, aux), grads = jax.value_and_grad(self.loss, has_aux=True)(params, expert, nominal, weights)
            updates, new_opt_state = optimiser.update(grads, opt_state, params)
            new_params = optax.apply_updates(params, updates)
            keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(stopped, o, n), new, old)  # noqa: E731
            carry = (keep(new_params, params), keep(new_opt_state, opt_state), stopped)
            return carry, {"constraint/loss": loss, **aux}

        (params, opt_state, stopped), history = jax.lax.scan(
            update, (params, opt_state, jnp.array(False)), None, length=self.backward_iters
        )
        metrics = jax.tree.map(lambda m: m[-1], history)
        metrics["constraint/early_stopped"] = stopped.astype(jnp.float32)
        return params, opt_state, metrics

"""The UAICRL constraint model: MC dropout and the information-theoretic objective (Eq. 6-8).

q(omega) is the dropout distribution of a ReLU MLP; each dropout key is one member omega_m,
its mask shared by every input. Each backward iteration is one Adam step on the negative of Eq. 8,
averaged over M fresh masks:

    1/M sum_m [ E_{D_e^G} sum_t log p_m  -  E_{D_hat^G} w sum_t log p_m
                - beta (mean (1 - p_m) on both sets)  +  alpha mean_{tau_bar steps} H[p_m(Phi | tau_bar_t)]
                - lambda (mean_traj sum_t z_m^2 on both sets) ],

with the ICRL importance weights and KL early stop (computed with the ensemble mean). The
augmented sets D^G are what the loop passes in: the data plus the FTG trajectories. tau_bar is
Proposition 2's out-of-distribution trajectory: each nominal trajectory with its inputs moved by
Gaussian noise of `ood_scale` per-feature standard deviations of the data. There, where no
likelihood term pins the members, the entropy term pulls them towards p = 1/2 ("unknown"); on
recorded steps (`ood_scale` = 0, the Gridworld's one-hot cells) the likelihood saturates them and
the term is inert. Like the beta regulariser it is a mean over steps. The logit penalty on each
member's logits z_m is ICRL's (`icrl.logit_penalty`).
The cost the policy sees is 1 - mean_m p_m over `num_masks` fixed masks; the mutual information of
Eq. 6, H[mean_m p_m] - mean_m H[p_m], is reported on the nominal and on the expert steps, and with
`ood_scale` > 0 the cost and its predictive entropy H[mean_m p_m] on tau_bar.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from uaicrl_jax.constraints.base import ConstraintBatch, bernoulli_entropy, masked_mean, trajectory_loglik
from uaicrl_jax.constraints.icrl import ICRLConstraint, logit_penalty
from uaicrl_jax.networks import DropoutMLP

COST_MASKS_SEED = 20240507  # the fixed ensemble members that define the cost the policy sees


@dataclasses.dataclass(frozen=True)
class MCDropoutConstraint(ICRLConstraint):
    dropout_rate: float = 0.2
    num_masks: int = 10  # M
    entropy_coeff: float = 0.01  # alpha of Eq. 8
    ood_scale: float = 0.0  # tau_bar: nominal inputs + N(0, (ood_scale * data std)^2); 0: the nominal steps

    @property
    def network(self) -> DropoutMLP:
        return DropoutMLP(self.hidden, 1, self.dropout_rate)

    @property
    def cells_suffice(self) -> bool:
        """As ICRL's, unless tau_bar moves each step's inputs by its own noise (`ood_scale` > 0)."""
        return super().cells_suffice and self.ood_scale == 0

    def member_probs(self, params: Any, obs: jax.Array, action: jax.Array, keys: jax.Array) -> jax.Array:
        """(M, ...) feasibility of each ensemble member (one dropout key each)."""
        return self.member_probs_of(params, self.inputs(obs, action), keys)

    def member_probs_of(self, params: Any, inputs: jax.Array, keys: jax.Array) -> jax.Array:
        """(M, ...) member feasibilities of (..., D) model inputs."""
        return jax.nn.sigmoid(self.member_logits_of(params, inputs, keys))

    def member_logits_of(self, params: Any, inputs: jax.Array, keys: jax.Array) -> jax.Array:
        """(M, ...) member logits of (..., D) model inputs."""

        def member(key):
            return self.apply_network(params, inputs, deterministic=False, rngs={"dropout": key})[..., 0]

        return jax.vmap(member)(keys)

    def cost_keys(self) -> jax.Array:
        return jax.random.split(jax.random.PRNGKey(COST_MASKS_SEED), self.num_masks)

    def feasibility(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return jnp.mean(self.member_probs(params, obs, action, self.cost_keys()), axis=0)

    def log_feasibility(self, params: Any, batch: ConstraintBatch) -> jax.Array:
        return jnp.log(jnp.maximum(self.feasibility(params, batch.obs, batch.action), 1e-6))

    def cost(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return 1.0 - self.feasibility(params, obs, action)

    def mutual_information(self, params: Any, batch: ConstraintBatch) -> jax.Array:
        """Eq. 6 averaged over the batch's steps."""
        members = self.member_probs(params, batch.obs, batch.action, self.cost_keys())
        total = bernoulli_entropy(jnp.mean(members, axis=0))
        return masked_mean(total - jnp.mean(bernoulli_entropy(members), axis=0), batch.mask)

    def out_of_distribution(self, expert: ConstraintBatch, nominal: ConstraintBatch, key: jax.Array) -> jax.Array:
        """(N, T, D) tau_bar: the nominal steps' inputs plus Gaussian noise of `ood_scale` times each
        feature's standard deviation over the present expert and nominal steps."""
        inputs = self.inputs(nominal.obs, nominal.action)
        width = inputs.shape[-1]  # the sets' trajectories may differ in length: flatten each to steps
        data = jnp.concatenate([self.inputs(expert.obs, expert.action).reshape(-1, width), inputs.reshape(-1, width)])
        present_step = (jnp.concatenate([expert.mask.reshape(-1), nominal.mask.reshape(-1)]) > 0)[:, None]
        present_step = present_step.astype(inputs.dtype)
        count = jnp.maximum(jnp.sum(present_step), 1.0)
        mean = jnp.sum(data * present_step, axis=0) / count
        std = jnp.sqrt(jnp.sum(jnp.square(data - mean) * present_step, axis=0) / count)
        return inputs + self.ood_scale * std * jax.random.normal(key, inputs.shape)

    def loss(self, params, expert: ConstraintBatch, nominal: ConstraintBatch, weights: jax.Array, key: jax.Array):
        keys = jax.random.split(key, self.num_masks)
        z_expert = self.member_logits_of(params, self.inputs(expert.obs, expert.action), keys)  # (M, N, T)
        z_nominal = self.member_logits_of(params, self.inputs(nominal.obs, nominal.action), keys)
        p_expert, p_nominal = jax.nn.sigmoid(z_expert), jax.nn.sigmoid(z_nominal)
        p_ood = p_nominal  # tau_bar: the recorded nominal steps, or their out-of-distribution neighbours
        if self.ood_scale > 0:
            ood = self.out_of_distribution(expert, nominal, jax.random.fold_in(key, self.num_masks))
            p_ood = self.member_probs_of(params, ood, keys)

        def member_objective(ze, zn, pe, pn, po):
            expert_ll = trajectory_loglik(jnp.log(jnp.maximum(pe, 1e-6)), expert)
            nominal_ll = trajectory_loglik(jnp.log(jnp.maximum(pn, 1e-6)), nominal, weights)
            regulariser = masked_mean(1.0 - pe, expert.mask) + masked_mean(1.0 - pn, nominal.mask)
            entropy = masked_mean(bernoulli_entropy(po), nominal.mask)  # per step, as the regulariser
            objective = expert_ll - nominal_ll - self.reg_coeff * regulariser + self.entropy_coeff * entropy
            if self.logit_coeff > 0:
                objective = objective - self.logit_coeff * logit_penalty(ze, zn, expert, nominal)
            return objective, (expert_ll, nominal_ll, entropy)

        objectives, (expert_ll, nominal_ll, entropy) = jax.vmap(member_objective)(
            z_expert, z_nominal, p_expert, p_nominal, p_ood
        )
        entropy_term = self.entropy_coeff * entropy
        metrics = {
            "constraint/expert_loglik": jnp.mean(expert_ll),
            "constraint/nominal_loglik": jnp.mean(nominal_ll),
            "constraint/member_entropy": jnp.mean(entropy),
            # alpha H against the likelihood terms: how much of Eq. 8 the epistemic term is
            "constraint/entropy_term_share": jnp.mean(
                entropy_term / (jnp.abs(expert_ll) + jnp.abs(nominal_ll) + entropy_term + 1e-8)
            ),
        }
        return -jnp.mean(objectives), metrics

    def diagnostics(self, params, expert: ConstraintBatch, nominal: ConstraintBatch) -> dict[str, jax.Array]:
        values = {
            "constraint/mutual_information_nominal": self.mutual_information(params, nominal),
            "constraint/mutual_information_expert": self.mutual_information(params, expert),
        }
        if self.ood_scale > 0:  # where Eq. 8's term acts: the cost and its predictive entropy on tau_bar
            ood = self.out_of_distribution(expert, nominal, jax.random.PRNGKey(COST_MASKS_SEED + 1))
            feasibility = jnp.mean(self.member_probs_of(params, ood, self.cost_keys()), axis=0)
            values["constraint/cost_ood"] = masked_mean(1.0 - feasibility, nominal.mask)
            values["constraint/predictive_entropy_ood"] = masked_mean(bernoulli_entropy(feasibility), nominal.mask)
        return values

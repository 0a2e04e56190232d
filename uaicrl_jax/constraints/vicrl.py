"""VICRL (Liu et al., 2023): a Beta posterior over the feasibility, with a KL to a Beta prior.

The network outputs (a, b) = softplus(MLP(s, a)) + 1e-3 of q(p) = Beta(a, b). The objective is the
evidence lower bound: the max-ent ICRL likelihood in expectation under q, with
E_q[log p] = digamma(a) - digamma(a + b) in closed form (the authors estimate it with one
reparameterised sample per step; the closed form has the same expectation, no variance, and
avoids Beta sampling, the slowest operation of a run on the CPU), minus
beta_reg [KL(Beta(a, b) || prior) averaged over expert and over nominal steps].
The cost is 1 - E[p] = b / (a + b) (the authors' Gridworld "mean" mode).
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
from jax.scipy.special import digamma, gammaln

from uaicrl_jax.constraints.base import ConstraintBatch, masked_mean, trajectory_loglik
from uaicrl_jax.constraints.icrl import ICRLConstraint
from uaicrl_jax.networks import MLP


def beta_kl(a: jax.Array, b: jax.Array, prior_a: float, prior_b: float) -> jax.Array:
    """KL(Beta(a, b) || Beta(prior_a, prior_b)), elementwise."""
    log_beta = lambda x, y: gammaln(x) + gammaln(y) - gammaln(x + y)  # noqa: E731
    return (
        log_beta(prior_a, prior_b)
        - log_beta(a, b)
        + (a - prior_a) * digamma(a)
        + (b - prior_b) * digamma(b)
        + (prior_a - a + prior_b - b) * digamma(a + b)
    )


@dataclasses.dataclass(frozen=True)
class VICRLConstraint(ICRLConstraint):
    uses_importance_weights: ClassVar[bool] = False  # the authors' VICRL has none (RA §4.5)

    prior: tuple[float, float] = (0.09, 0.01)  # authors' Gridworld prior (mean 0.9)
    kl_coeff: float = 0.1

    @property
    def network(self) -> MLP:
        return MLP(self.hidden, 2)

    def concentrations(self, params: Any, obs: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = jax.nn.softplus(self.apply_network(params, self.inputs(obs, action))) + 1e-3
        return out[..., 0], out[..., 1]

    def cost(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        a, b = self.concentrations(params, obs, action)
        return b / (a + b)

    def loss(self, params, expert: ConstraintBatch, nominal: ConstraintBatch, weights: jax.Array, key: jax.Array):
        del weights, key
        terms, kls = [], []
        for batch in (expert, nominal):
            a, b = self.concentrations(params, batch.obs, batch.action)
            terms.append(trajectory_loglik(digamma(a) - digamma(a + b), batch))
            kls.append(masked_mean(beta_kl(a, b, *self.prior), batch.mask))
        expert_ll, nominal_ll = terms
        loss = -(expert_ll - nominal_ll) + self.kl_coeff * (kls[0] + kls[1])
        return loss, {"constraint/expert_loglik": expert_ll, "constraint/nominal_loglik": nominal_ll}

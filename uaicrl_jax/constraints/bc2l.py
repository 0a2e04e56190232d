"""BC2L: a binary classifier of expert (feasible) vs nominal (infeasible) steps, no max-ent framework.

L = BCE(p(expert steps), 1) + BCE(p(nominal steps), 0), per-step means, full-batch Adam steps.
(The authors' Gridworld variant classifies whole trajectories by prod_t p; we use the per-step
classifier of their MuJoCo code, reference_algorithms.md §4.3.)
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax

from uaicrl_jax.constraints.base import ConstraintBatch, masked_mean
from uaicrl_jax.constraints.icrl import ICRLConstraint


@dataclasses.dataclass(frozen=True)
class BC2LConstraint(ICRLConstraint):
    uses_importance_weights: ClassVar[bool] = False

    def loss(self, params, expert: ConstraintBatch, nominal: ConstraintBatch, weights: jax.Array, key: jax.Array):
        del weights, key
        expert_term = masked_mean(self.log_feasibility(params, expert), expert.mask)
        nominal_term = masked_mean(jax.nn.log_sigmoid(-self.logit(params, nominal.obs, nominal.action)), nominal.mask)
        return -(expert_term + nominal_term), {"constraint/expert_loglik": expert_term}

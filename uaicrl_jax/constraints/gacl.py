"""GACL: a GAIL-style discriminator D(s, a) whose log D is added to the reward (no constraint).

D is trained like BC2L's classifier (expert 1, nominal 0). Its "cost" is -log D >= 0, which the
loop applies with a fixed multiplier of 1 and no dual update, so the solver maximises
r + log D (paper Section 6, Table 1: no constraint optimisation, no max-ent).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax

from uaicrl_jax.constraints.bc2l import BC2LConstraint


@dataclasses.dataclass(frozen=True)
class GACLDiscriminator(BC2LConstraint):
    def cost(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        return -jax.nn.log_sigmoid(self.logit(params, obs, action))

"""Constraint models behind one interface (`base.ConstraintModel`)."""

from uaicrl_jax.constraints.base import ConstraintBatch, ConstraintModel
from uaicrl_jax.constraints.icrl import ICRLConstraint

__all__ = ["ConstraintBatch", "ConstraintModel", "ICRLConstraint"]

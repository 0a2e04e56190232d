"""Constraint models behind one interface (`base.ConstraintModel`) and one registry.

`make(name, section, **shared)` builds model `name` from a run's `constraint` section
(`config.ConstraintConfig`) and the settings every model takes (`shared`: hidden sizes, learning
rate, backward iterations, ...). Add a model with `register(name, factory)`, where
`factory(section, **shared)` returns a `ConstraintModel`; `--set constraint.model=NAME` selects it.
"""

from __future__ import annotations

from typing import Any, Callable

from uaicrl_jax.constraints.base import ConstraintBatch, ConstraintModel
from uaicrl_jax.constraints.bc2l import BC2LConstraint
from uaicrl_jax.constraints.gacl import GACLDiscriminator
from uaicrl_jax.constraints.icrl import ICRLConstraint
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint
from uaicrl_jax.constraints.vicrl import VICRLConstraint

ModelFactory = Callable[..., ConstraintModel]  # (constraint section, **shared settings) -> model

_MODELS: dict[str, ModelFactory] = {
    "icrl": lambda section, **shared: ICRLConstraint(**shared),
    "bc2l": lambda section, **shared: BC2LConstraint(**shared),
    "gacl": lambda section, **shared: GACLDiscriminator(**shared),
    "vicrl": lambda section, **shared: VICRLConstraint(
        **shared, prior=tuple(section.vicrl_prior), kl_coeff=section.vicrl_kl_coeff
    ),
    "mc_dropout": lambda section, **shared: MCDropoutConstraint(
        **shared,
        dropout_rate=section.dropout_rate,
        num_masks=section.num_masks,
        entropy_coeff=section.entropy_coeff,
        ood_scale=section.ood_scale,
    ),
}


def register(name: str, factory: ModelFactory) -> None:
    """Add constraint model `name`: `factory(section, **shared)` returns a `ConstraintModel`."""
    if name in _MODELS:
        raise ValueError(f"constraint model {name!r} is already registered")
    _MODELS[name] = factory


def names() -> list[str]:
    """The registered constraint models."""
    return list(_MODELS)


def make(name: str, section: Any, **shared: Any) -> ConstraintModel:
    """Constraint model `name` from a run's constraint section and the settings every model takes."""
    if name not in _MODELS:
        raise ValueError(f"constraint model {name!r} is not one of {', '.join(names())}")
    return _MODELS[name](section, **shared)


__all__ = ["ConstraintBatch", "ConstraintModel", "ICRLConstraint", "ModelFactory", "make", "names", "register"]

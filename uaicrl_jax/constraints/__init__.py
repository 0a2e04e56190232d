"""Constraint models behind one interface (`base.ConstraintModel`) and one registry.

`make(name, section, **shared)` builds model `name` from a run's `constraint` section
(`config.ConstraintConfig`) and the settings every model takes (`shared`: hidden sizes, learning
rate, backward iterations, ...). Add a model with `register(name, factory)`, where
`factory(section, **shared)` returns a `ConstraintModel`; `--set constraint.model=NAME` selects it.
A model that reads the section's `logit_coeff` (the logit penalty of the maximum-entropy models) is
registered with `logit_penalty=True`; a run refuses a non-zero `logit_coeff` for any other model.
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
    "icrl": lambda section, **shared: ICRLConstraint(**shared, logit_coeff=section.logit_coeff),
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
        logit_coeff=section.logit_coeff,
    ),
}
_LOGIT_PENALTY = {"icrl", "mc_dropout"}  # the models that read `logit_coeff`


def register(name: str, factory: ModelFactory, logit_penalty: bool = False) -> None:
    """Add constraint model `name`: `factory(section, **shared)` returns a `ConstraintModel`;
    `logit_penalty`: the factory reads `section.logit_coeff`."""
    if name in _MODELS:
        raise ValueError(f"constraint model {name!r} is already registered")
    _MODELS[name] = factory
    if logit_penalty:
        _LOGIT_PENALTY.add(name)


def logit_penalty_models() -> list[str]:
    """The registered models that read the constraint section's `logit_coeff`."""
    return [name for name in _MODELS if name in _LOGIT_PENALTY]


def names() -> list[str]:
    """The registered constraint models."""
    return list(_MODELS)


def make(name: str, section: Any, **shared: Any) -> ConstraintModel:
    """Constraint model `name` from a run's constraint section and the settings every model takes."""
    if name not in _MODELS:
        raise ValueError(f"constraint model {name!r} is not one of {', '.join(names())}")
    return _MODELS[name](section, **shared)


__all__ = [
    "ConstraintBatch",
    "ConstraintModel",
    "ICRLConstraint",
    "ModelFactory",
    "logit_penalty_models",
    "make",
    "names",
    "register",
]

"""Constraint models behind one interface (`base.ConstraintModel`) and one registry.

`make(name, section, **shared)` builds model `name` from a run's `constraint` section
(`config.ConstraintConfig`) and the settings every model takes (`shared`: hidden sizes, learning
rate, backward iterations, ...). Add a model with `register(name, factory)`, where
`factory(section, **shared)` returns a `ConstraintModel`; `--set constraint.model=NAME` selects it.
`reads` names the section's fields the factory takes beyond `shared` (ICRL: `logit_coeff`, the
logit penalty; MC dropout: its masks and Eq. 8's term too); a run refuses any such field set away
from its default when its model does not read it, so that config.json records only what ran.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable

from uaicrl_jax.constraints.base import ConstraintBatch, ConstraintModel
from uaicrl_jax.constraints.bc2l import BC2LConstraint
from uaicrl_jax.constraints.gacl import GACLDiscriminator
from uaicrl_jax.constraints.icrl import ICRLConstraint
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint
from uaicrl_jax.constraints.vicrl import VICRLConstraint

ModelFactory = Callable[..., ConstraintModel]  # (constraint section, **shared settings) -> model

_MODELS: dict[str, ModelFactory] = {}
_READS: dict[str, frozenset[str]] = {}  # the section fields each factory reads beyond the shared settings


def register(name: str, factory: ModelFactory, reads: Iterable[str] = ()) -> None:
    """Add constraint model `name`: `factory(section, **shared)` returns a `ConstraintModel`;
    `reads`: the constraint-section fields it takes from `section` (e.g. `logit_coeff`)."""
    if name in _MODELS:
        raise ValueError(f"constraint model {name!r} is already registered")
    _MODELS[name] = factory
    _READS[name] = frozenset(reads)


register("icrl", lambda section, **shared: ICRLConstraint(**shared, logit_coeff=section.logit_coeff), ["logit_coeff"])
register("bc2l", lambda section, **shared: BC2LConstraint(**shared))
register("gacl", lambda section, **shared: GACLDiscriminator(**shared))
register(
    "vicrl",
    lambda section, **shared: VICRLConstraint(
        **shared, prior=tuple(section.vicrl_prior), kl_coeff=section.vicrl_kl_coeff
    ),
    ["vicrl_prior", "vicrl_kl_coeff"],
)
_MC_DROPOUT_FIELDS = ("dropout_rate", "num_masks", "entropy_coeff", "ood_scale", "logit_coeff")
register(
    "mc_dropout",
    lambda section, **shared: MCDropoutConstraint(**shared, **{f: getattr(section, f) for f in _MC_DROPOUT_FIELDS}),
    _MC_DROPOUT_FIELDS,
)


def reads(name: str) -> frozenset[str]:
    """The constraint-section fields model `name` reads beyond the shared settings."""
    return _READS[name]


def model_fields() -> list[str]:
    """The constraint-section fields some registered model reads, in a fixed order."""
    return sorted(set().union(*_READS.values()))


def readers(field: str) -> list[str]:
    """The registered models that read constraint-section `field`."""
    return [name for name in _MODELS if field in _READS[name]]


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
    "make",
    "model_fields",
    "names",
    "readers",
    "reads",
    "register",
]

"""Every numeric config field is checked before anything compiles: finite, and inside its interval."""

from __future__ import annotations

import dataclasses

import pytest

from uaicrl_jax import constraints
from uaicrl_jax.config import (
    RANGES,
    ConfigError,
    ConstraintConfig,
    TrainConfig,
    fitted_fields,
    from_dict,
    method_defaults,
    numeric_fields,
    validate,
)
from uaicrl_jax.methods import METHODS
from uaicrl_jax.presets import EPISTEMIC_TERM, LOGIT_COEFF, preset

# the defaults, and a forward-solver preset (its PPO section is the one a run on the task resolves)
CONFIGS = {"train": (TrainConfig(), validate), "forward": (preset("dlpo", "blocked-halfcheetah"), validate)}


def with_value(config, dotted: str, value):
    """`config` with the field `dotted` set to `value` (a tuple field: its first entry)."""
    head, _, rest = dotted.partition(".")
    current = getattr(config, head)
    if rest:
        return dataclasses.replace(config, **{head: with_value(current, rest, value)})
    if isinstance(current, tuple):
        value = (value, *current[1:])
    return dataclasses.replace(config, **{head: value})


def outside(bounds: tuple) -> float:
    """A value just outside an interval of `RANGES`."""
    low, high, low_in, _ = bounds
    return low - 1 if low_in else low


def cases():
    for kind, (config, _) in CONFIGS.items():
        for name in dict(numeric_fields(config)):
            yield pytest.param(kind, name, id=f"{kind}:{name}")


def test_every_numeric_field_has_a_range_and_the_defaults_are_inside():
    for config, check in CONFIGS.values():
        assert not [name for name, _ in numeric_fields(config) if name not in RANGES]
        check(config)


@pytest.mark.parametrize("kind, name", list(cases()))
def test_a_value_outside_a_fields_range_or_not_finite_is_refused_naming_the_field(kind, name):
    config, check = CONFIGS[kind]
    with pytest.raises(ConfigError, match="nan|finite"):
        check(with_value(config, name, float("nan")))
    if RANGES[name] is None:  # checked where it is used (test_cli, test_forward_runs)
        return
    with pytest.raises(ConfigError) as refused:
        check(with_value(config, name, outside(RANGES[name])))
    text = str(refused.value)
    short = name.rsplit(".", 1)[-1]
    assert "\n" not in text and any(n in text for n in (name, short, short.replace("_", " "))), text


def test_a_config_recorded_before_a_field_existed_loads_with_the_value_it_ran_with():
    """DLPO's critic torso, the gradient clip and the policy's mean became options (defaults mlp,
    per_network, tanh) after runs had been recorded with the authors' LayerNorm torso, joint clip and
    free mean: their config.json, without the fields, reruns and resumes as they ran."""
    recorded = dataclasses.asdict(preset("dlpo", "blocked-halfcheetah"))
    current = from_dict(TrainConfig, recorded).ppo  # a current file keeps its values
    assert (current.quantile_torso, current.gradient_clip, current.policy_mean) == ("mlp", "per_network", "tanh")
    for field in ("quantile_torso", "gradient_clip", "policy_mean"):
        del recorded["ppo"][field]
    old = from_dict(TrainConfig, recorded).ppo
    assert (old.quantile_torso, old.gradient_clip, old.policy_mean) == ("layernorm", "joint", "free")


def test_a_logit_penalty_is_refused_for_a_model_that_would_ignore_it():
    """BC2L's, GACL's and VICRL's models have no logit term and a forward solver no model: a non-zero
    `constraint.logit_coeff` there would be recorded in config.json and do nothing. The presets give
    them 0 and the maximum-entropy models the penalty; the fitted model decides, not the method."""
    for method in ("bc2l", "gacl", "vicrl", "ppo-lag"):
        config = validate(preset(method, "point-ledge"))
        assert config.constraint.logit_coeff == 0
        models = r"icrl, mc_dropout(, [\w-]+)*"  # and any registered from a test module
        refusal = rf"logit_coeff=0.1 is read by the {models} constraint models only, and method '{method}'"
        with pytest.raises(ConfigError, match=refusal):
            validate(with_value(config, "constraint.logit_coeff", 0.1))
    for method in ("icrl", "uaicrl", "uaicrl-nrs", "uaicrl-nda"):
        assert validate(preset(method, "point-ledge")).constraint.logit_coeff == LOGIT_COEFF
    as_icrl = with_value(preset("bc2l", "point-ledge"), "constraint.model", "icrl")
    assert validate(with_value(as_icrl, "constraint.logit_coeff", 0.1)).constraint.logit_coeff == 0.1


def test_every_preset_records_only_the_constraint_terms_its_model_reads():
    """Eq. 8's epistemic term (`entropy_coeff`, `ood_scale`) is MC dropout's alone; ICRL's config.json
    recorded alpha 0.1 on out-of-distribution neighbours that never ran when the presets gave it to
    every ICRL-family method. On every task and for every method, a model-specific field off its
    default is one the fitted model reads; set for another model, it is refused in one sentence."""
    default = ConstraintConfig()
    configs = [method_defaults(method) for method in METHODS]  # the Gridworld
    configs += [preset(method, task) for task in ("point-wall", "blocked-halfcheetah") for method in METHODS]
    for config in configs:
        changed = {
            f for f in constraints.model_fields() if getattr(validate(config).constraint, f) != getattr(default, f)
        }
        assert changed <= fitted_fields(config), (config.env.name, config.method, changed - fitted_fields(config))
    for method in ("uaicrl", "uaicrl-nrs"):
        assert all(getattr(preset(method, "point-wall").constraint, f) == v for f, v in EPISTEMIC_TERM.items())
    icrl = preset("icrl", "point-wall")
    assert icrl.constraint.ood_scale == 0 and icrl.constraint.entropy_coeff == default.entropy_coeff
    refusal = r"constraint.ood_scale=1.0 is read by the mc_dropout constraint models only, and method 'icrl' fits"
    with pytest.raises(ConfigError, match=refusal):
        validate(with_value(icrl, "constraint.ood_scale", 1.0))
    with pytest.raises(ConfigError, match=r"constraint.num_masks=4 is read by the mc_dropout .* method 'ppo-lag'"):
        validate(with_value(preset("ppo-lag", "point-wall"), "constraint.num_masks", 4))
    as_mc_dropout = with_value(preset("uaicrl-nda", "point-wall"), "constraint.model", "mc_dropout")
    assert validate(with_value(as_mc_dropout, "constraint.ood_scale", 1.0)).constraint.ood_scale == 1.0

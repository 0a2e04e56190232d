import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from uaicrl_jax import risk


def test_cvar_of_uniform_quantiles():
    num = 1000
    quantiles = risk.quantile_levels(num)  # the quantiles of U(0, 1)
    for alpha in (0.05, 0.25, 0.5, 1.0):
        assert float(risk.cvar(quantiles, alpha)) == pytest.approx(1 - alpha / 2, abs=1e-3)
    assert float(risk.cvar(quantiles, 1.0)) == pytest.approx(float(risk.expectation(quantiles)), rel=1e-5)


def test_cvar_of_normal_matches_closed_form():
    num = 4000
    quantiles = jnp.asarray(stats.norm.ppf(np.asarray(risk.quantile_levels(num), np.float64)), jnp.float32)
    for alpha in (0.05, 0.25, 0.95):
        closed = stats.norm.pdf(stats.norm.ppf(1 - alpha)) / alpha
        assert float(risk.cvar(2.0 + 3.0 * quantiles, alpha)) == pytest.approx(2.0 + 3.0 * closed, abs=2e-2)


def test_cvar_exact_on_discrete_atoms_with_partial_atom():
    quantiles = jnp.array([0.0, 0.0, 1.0, 4.0])  # four atoms of mass 1/4
    assert float(risk.cvar(quantiles, 0.25)) == pytest.approx(4.0)
    assert float(risk.cvar(quantiles, 0.375)) == pytest.approx((0.25 * 4 + 0.125 * 1) / 0.375)
    assert float(risk.var(quantiles, 0.25)) == 4.0 and float(risk.var(quantiles, 0.5)) == 1.0
    batched = risk.risk(jnp.stack([quantiles, 2 * quantiles]), "cvar", 0.25)
    np.testing.assert_allclose(batched, [4.0, 8.0])


def test_check_risk_messages():
    risk.check_risk("cvar", 0.25)
    with pytest.raises(ValueError, match="risk level 0 is outside"):
        risk.check_risk("cvar", 0)
    with pytest.raises(ValueError, match="'entropic' is not one of"):
        risk.check_risk("entropic", 0.5)

    assert math.isclose(float(risk.risk(jnp.array([1.0, 3.0]), "expectation", 0.1)), 2.0)

"""Risk measures of a cost return given by N equally weighted quantiles (Eq. 4).

Quantiles q_0 <= ... <= q_{N-1} sit at levels tau_i = (i + 0.5) / N; atom i carries the
probability mass of the interval [i/N, (i+1)/N). High cost is bad, so the tail that matters is
the upper one: CVaR_alpha is the mean of the worst alpha-fraction of the distribution
(alpha = 1 is the expectation), VaR_alpha its (1 - alpha)-quantile. Two further measures the paper
names as future work: Wang's distortion (level = eta >= 0, the shift of the normal quantile
towards high costs; eta = 0 is the expectation) and the entropic VaR at level alpha in (0, 1].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

RISK_MEASURES = ("expectation", "cvar", "var", "wang", "evar")


def check_risk(measure: str, level: float) -> None:
    """Raise a clear error for a measure or level the solvers do not accept."""
    if measure not in RISK_MEASURES:
        raise ValueError(f"risk measure {measure!r} is not one of {', '.join(RISK_MEASURES)}")
    if measure == "wang":
        if not 0.0 <= float(level) < float("inf"):
            raise ValueError(f"risk level {level} of the Wang measure is eta, which must be finite and >= 0")
    elif not 0.0 < float(level) <= 1.0:
        raise ValueError(f"risk level {level} is outside (0, 1]; CVaR at level 1 is the expectation")


def quantile_levels(num_quantiles: int) -> jax.Array:
    """(N,) midpoints tau_i = (i + 0.5) / N."""
    return (jnp.arange(num_quantiles, dtype=jnp.float32) + 0.5) / num_quantiles


def expectation(quantiles: jax.Array) -> jax.Array:
    """(...,) mean of (..., N) quantiles."""
    return jnp.mean(quantiles, axis=-1)


def cvar(quantiles: jax.Array, level: jax.Array | float) -> jax.Array:
    """(...,) upper-tail CVaR_alpha of sorted (..., N) quantiles, exact for the N atoms."""
    num = quantiles.shape[-1]
    lower_edges = jnp.arange(num, dtype=quantiles.dtype) / num
    upper_edges = lower_edges + 1.0 / num
    tail_start = 1.0 - jnp.asarray(level, quantiles.dtype)
    overlap = jnp.clip(upper_edges - jnp.maximum(lower_edges, tail_start), 0.0, 1.0 / num)
    return jnp.sum(quantiles * overlap, axis=-1) / jnp.sum(overlap)


def var(quantiles: jax.Array, level: jax.Array | float) -> jax.Array:
    """(...,) the (1 - alpha)-quantile: the atom whose interval holds level 1 - alpha."""
    num = quantiles.shape[-1]
    index = jnp.clip(jnp.floor((1.0 - level) * num).astype(jnp.int32), 0, num - 1)
    return jnp.take(quantiles, index, axis=-1)


def wang(quantiles: jax.Array, eta: jax.Array | float) -> jax.Array:
    """(...,) Wang's distorted mean: atom i weighs g((i+1)/N) - g(i/N), g(u) = Phi(Phi^-1(u) - eta).

    For a normal cost N(mu, sigma^2) it is mu + eta sigma; eta > 0 weighs the high costs more."""
    num = quantiles.shape[-1]
    edges = jnp.arange(num + 1, dtype=quantiles.dtype) / num
    distorted = jax.scipy.stats.norm.cdf(jax.scipy.stats.norm.ppf(edges) - eta)  # ppf(0) = -inf -> 0
    return jnp.sum(quantiles * jnp.diff(distorted), axis=-1)


def evar(quantiles: jax.Array, level: jax.Array | float, num_grid: int = 241) -> jax.Array:
    """(...,) entropic VaR_alpha = inf_{z>0} (log E[exp(z X)] - log alpha) / z of the N atoms.

    The infimum is taken over a log-spaced grid of z scaled by the spread of the atoms; for a normal
    cost it is mu + sigma sqrt(-2 log alpha), for alpha = 1 the expectation (the limit z -> 0)."""
    num = quantiles.shape[-1]
    mean = jnp.mean(quantiles, axis=-1, keepdims=True)
    spread = jnp.std(quantiles, axis=-1, keepdims=True) + 1e-8
    z = jnp.exp(jnp.linspace(-8.0, 6.0, num_grid, dtype=quantiles.dtype)) / spread  # (..., G)
    centred = (quantiles - mean)[..., None, :] * z[..., :, None]  # (..., G, N)
    log_mgf = jax.scipy.special.logsumexp(centred, axis=-1) - jnp.log(num)
    bound = (log_mgf - jnp.log(jnp.asarray(level, quantiles.dtype))) / z
    return mean[..., 0] + jnp.min(bound, axis=-1)


def risk(quantiles: jax.Array, measure: str, level: jax.Array | float) -> jax.Array:
    """Apply the named risk measure over the last axis."""
    if measure == "expectation":
        return expectation(quantiles)
    if measure == "cvar":
        return cvar(quantiles, level)
    if measure == "var":
        return var(quantiles, level)
    if measure == "wang":
        return wang(quantiles, level)
    if measure == "evar":
        return evar(quantiles, level)
    raise ValueError(f"risk measure {measure!r} is not one of {', '.join(RISK_MEASURES)}")

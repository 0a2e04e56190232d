"""Distributional cost critic of DLPO: N quantiles of the cost return Z(s), and their TD loss.

Two heads over a shared torso of ReLU layers:
- `SplineQuantiles` (the paper's, Luo et al. 2022): a monotone rational-quadratic spline maps the
  fixed quantile levels tau_i = (i + 0.5) / N on [0, 1] to [b, b + a], so the quantiles never cross.
  K bins with softmax widths and heights and softplus knot derivatives, all K + 1 of them learned.
- `PlainQuantiles` (QR-DQN): N outputs, sorted so they are quantiles.
Trained by quantile-Huber regression on distributional Bellman targets c + gamma (1 - terminated)
Z(s') (Dabney et al. 2018). The Huber threshold kappa must be small against the spread of the
returns: within |u| <= kappa the loss is quadratic and regresses expectiles, not quantiles. DLPO's
costs are divided by the std of their discounted return, so returns spread over O(1) and the
usual kappa = 1 (for returns of order 100) bends the tail (`PPOConfig.huber_kappa` is 0.02).

The torso (`TORSOS`): "mlp" (the default) is a plain ReLU MLP, as every other critic here, with a
softplus scale head; "layernorm" is the authors' (LayerNorm before each ReLU, an exp scale head).
With Dense biases starting at 0 a LayerNorm-ReLU torso is blind to the magnitude of its input at
init: LayerNorm(W (c x)) = LayerNorm(W x) for every c > 0, so the critic first ranks states by the
direction of their normalised observation only. On point-ledge, whose cost is paid past a
boundary, its first values do not grade how far past it a state lies, and DLPO with it runs over
the ledge and stays there, where PPO-Lag, whose MLP critic grades the states from its first
updates, and DLPO with the MLP torso stand clear (docs/algorithms.md). Without LayerNorm
the features grow with the input, so the scale head is a softplus (grows linearly) rather than an
exp (overflows far from the data).
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from uaicrl_jax.risk import quantile_levels

MIN_BIN = 1e-3  # smallest bin width / height share and knot derivative


def rational_quadratic_spline(
    x: jax.Array, widths: jax.Array, heights: jax.Array, derivatives: jax.Array, low: jax.Array, scale: jax.Array
) -> jax.Array:
    """Evaluate a monotone RQ spline from [0, 1] to [low, low + scale] at points x (N,).

    widths, heights: (K,) positive, each summing to 1; derivatives: (K + 1,) positive knot slopes
    in the units of the normalised spline (heights over widths). Gregory & Delbourgo (1982)."""
    knots_x = jnp.concatenate([jnp.zeros(1, x.dtype), jnp.cumsum(widths)]).at[-1].set(1.0)
    knots_y = jnp.concatenate([jnp.zeros(1, x.dtype), jnp.cumsum(heights)]).at[-1].set(1.0)
    bin_index = jnp.clip(jnp.searchsorted(knots_x, x, side="right") - 1, 0, widths.shape[0] - 1)
    x0, width = knots_x[bin_index], widths[bin_index]
    y0, height = knots_y[bin_index], heights[bin_index]
    d0, d1 = derivatives[bin_index], derivatives[bin_index + 1]
    slope = height / width
    theta = (x - x0) / width
    mix = theta * (1.0 - theta)
    y = y0 + height * (slope * theta**2 + d0 * mix) / (slope + (d0 + d1 - 2.0 * slope) * mix)
    return low + scale * y


TORSOS = ("mlp", "layernorm")


class Torso(nn.Module):
    hidden: Sequence[int] = (256, 256)
    kind: str = "mlp"  # one of TORSOS

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        x = obs
        for size in self.hidden:
            x = nn.Dense(size)(x)
            x = nn.relu(nn.LayerNorm()(x) if self.kind == "layernorm" else x)
        return x


class SplineQuantiles(nn.Module):
    """obs (..., d) -> (..., N) non-decreasing quantiles of Z(s) at tau_i = (i + 0.5) / N."""

    num_quantiles: int = 64
    num_bins: int = 64
    hidden: Sequence[int] = (256, 256)
    torso: str = "mlp"  # one of TORSOS

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        features = Torso(self.hidden, self.torso)(obs)
        k = self.num_bins
        raw = nn.Dense(3 * k + 1)(features)
        share = 1.0 - MIN_BIN * k
        widths = MIN_BIN + share * jax.nn.softmax(raw[..., :k], axis=-1)
        heights = MIN_BIN + share * jax.nn.softmax(raw[..., k : 2 * k], axis=-1)
        derivatives = MIN_BIN + jax.nn.softplus(raw[..., 2 * k :])
        scale = (jnp.exp if self.torso == "layernorm" else jax.nn.softplus)(nn.Dense(1)(features))[..., 0]
        low = nn.Dense(1)(features)[..., 0]
        taus = quantile_levels(self.num_quantiles)
        spline = rational_quadratic_spline
        for _ in range(obs.ndim - 1):
            spline = jax.vmap(spline, in_axes=(None, 0, 0, 0, 0, 0))
        return spline(taus, widths, heights, derivatives, low, scale)


class PlainQuantiles(nn.Module):
    """obs (..., d) -> (..., N) quantiles (sorted outputs of a linear layer)."""

    num_quantiles: int = 64
    hidden: Sequence[int] = (256, 256)
    torso: str = "mlp"  # one of TORSOS

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.sort(nn.Dense(self.num_quantiles)(Torso(self.hidden, self.torso)(obs)), axis=-1)


def quantile_huber_loss(quantiles: jax.Array, targets: jax.Array, kappa: float) -> jax.Array:
    """Mean over the batch of sum_j mean_i |tau_i - 1[u_ij < 0]| H_kappa(u_ij), u_ij = target_j - q_i.

    quantiles: (B, N) predicted; targets: (B, M) target samples (held fixed by the caller)."""
    taus = quantile_levels(quantiles.shape[-1]).astype(quantiles.dtype)
    errors = targets[:, None, :] - quantiles[:, :, None]  # (B, N, M)
    huber = jnp.where(jnp.abs(errors) <= kappa, 0.5 * errors**2, kappa * (jnp.abs(errors) - 0.5 * kappa))
    weight = jnp.abs(taus[None, :, None] - (errors < 0).astype(quantiles.dtype))
    return jnp.mean(jnp.sum(jnp.mean(weight * huber / kappa, axis=1), axis=-1))


def bellman_targets(
    cost: jax.Array, next_quantiles: jax.Array, terminated: jax.Array, gamma: jax.Array | float
) -> jax.Array:
    """(B, N) distributional targets c + gamma (1 - terminated) Z(s'), without gradient."""
    return jax.lax.stop_gradient(cost[:, None] + gamma * (1.0 - terminated[:, None]) * next_quantiles)

"""Flax network factories."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


class MLP(nn.Module):
    """ReLU MLP: (..., D) -> (..., out)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


def mlp_apply_split(params: dict, shared: jax.Array, varying: jax.Array) -> jax.Array:
    """(..., K, out) `MLP` outputs at the inputs concat(shared, varying[..., k, :]) for shared (..., D)
    and varying (..., K, A): `MLP.apply` on the broadcast inputs, with the first layer's product for
    `shared` computed once instead of K times."""
    layers = [params["params"][f"Dense_{i}"] for i in range(len(params["params"]))]
    kernel, size = layers[0]["kernel"], shared.shape[-1]
    x = (shared @ kernel[:size] + layers[0]["bias"])[..., None, :] + varying @ kernel[size:]
    for layer in layers[1:]:
        x = nn.relu(x) @ layer["kernel"] + layer["bias"]
    return x


class DropoutMLP(nn.Module):
    """ReLU MLP with dropout after every hidden layer; one mask per call, shared by the whole batch.

    Sharing the mask over the batch makes each dropout key one member omega_m ~ q(omega) of the
    MC-dropout ensemble (Gal & Ghahramani), evaluated on every input.
    """

    hidden: Sequence[int]
    out: int
    rate: float

    @nn.compact
    def __call__(self, x: jax.Array, deterministic: bool = True) -> jax.Array:
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
            x = nn.Dropout(self.rate, broadcast_dims=tuple(range(x.ndim - 1)))(x, deterministic=deterministic)
        return nn.Dense(self.out)(x)


class GaussianPolicy(nn.Module):
    """obs (..., D) -> (mean (..., A), log_std (A,)): a diagonal Gaussian with a state-independent std.

    As the authors' PPO-Lag (SB3): ReLU hidden layers with orthogonal sqrt(2) init, the mean head
    at gain 0.01, log_std initialised to 0. Sampled actions are left unsquashed; the environment
    clips them to its bounds (so the log-probability is that of the unclipped sample). With
    `mean_box = (low, high)` the mean is low + (high - low) (1 + tanh(head)) / 2, inside the action
    box, so that some samples always land inside it; without it (the authors') the mean is the head.
    The head (..., A), before any squash, is sown as `intermediates/head` (apply with
    `mutable="intermediates"` to read it)."""

    hidden: Sequence[int]
    action_size: int
    mean_box: tuple[tuple[float, ...], tuple[float, ...]] | None = None

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = obs
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, kernel_init=nn.initializers.orthogonal(2**0.5))(x))
        mean = nn.Dense(self.action_size, kernel_init=nn.initializers.orthogonal(0.01))(x)
        self.sow("intermediates", "head", mean)
        if self.mean_box is not None:
            low, high = (jnp.asarray(bound, mean.dtype) for bound in self.mean_box)
            mean = low + (high - low) * 0.5 * (1.0 + jnp.tanh(mean))
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_size,))
        return mean, log_std


def apply_with_head(policy: GaussianPolicy, params: dict, obs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(mean (..., A), log_std (A,), head (..., A): the mean before any squash) of `policy` at `obs`."""
    (mean, log_std), sown = policy.apply(params, obs, mutable="intermediates")
    return mean, log_std, sown["intermediates"]["head"][0]


def with_log_std(policy_params: dict, log_std: jax.Array) -> dict:
    """`GaussianPolicy` parameters with their log_std (A,) replaced by `log_std`."""
    return {**policy_params, "params": {**policy_params["params"], "log_std": log_std}}


def floor_log_std(policy_params: dict, floor: float) -> dict:
    """`GaussianPolicy` parameters with log_std raised to at least `floor` (a projection after a step)."""
    return with_log_std(policy_params, jnp.maximum(policy_params["params"]["log_std"], floor))


def initial_log_std(policy_params: dict) -> dict:
    """`GaussianPolicy` parameters with log_std back at its initial value 0 (std 1), the mean kept."""
    return with_log_std(policy_params, jnp.zeros_like(policy_params["params"]["log_std"]))


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, action: jax.Array) -> jax.Array:
    """(...,) log N(action; mean, diag(exp(log_std)^2)), summed over the last axis."""
    z = (action - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """() entropy of the diagonal Gaussian: sum(log_std + 0.5 log(2 pi e))."""
    return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e))

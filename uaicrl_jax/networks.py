"""Flax network factories."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax


class MLP(nn.Module):
    """ReLU MLP: (..., D) -> (..., out)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out)(x)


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

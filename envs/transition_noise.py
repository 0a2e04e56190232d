"""Transition noise added to (qpos, qvel) after each physics step of the MuJoCo tasks.

Two modes:
- "gaussian" (default, the paper, Appendix C.2): i.i.d. N(0, sigma) on every qpos and qvel
  coordinate. A noisy free-joint quaternion is renormalised so the state stays a valid pose.
- "reference" (the authors' code, reference_environments.md §1.0): U(-sigma, sigma) on every qpos
  coordinate, and N(0, sigma) (HalfCheetah, Ant) or U(-sigma, sigma) (Walker, Swimmer, Pendulum) on
  every qvel coordinate; quaternions are left unnormalised, as there.
Both draw from the environment's own key, so parallel environments and seeds see different noise
(the authors' fixed-seed stream shared by all environments is not reproduced).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

NOISE_MODES = ("gaussian", "reference")
QVEL_LAWS = ("normal", "uniform")


def symmetric_uniform(key: jax.Array, shape: tuple[int, ...], scale: float, dtype) -> jax.Array:
    """U(-scale, scale) of `shape`."""
    return jax.random.uniform(key, shape, dtype, minval=-scale, maxval=scale)


def scaled_normal(key: jax.Array, shape: tuple[int, ...], scale: float, dtype) -> jax.Array:
    """N(0, scale^2) of `shape`."""
    return scale * jax.random.normal(key, shape, dtype)


def draw(key: jax.Array, law: str, shape: tuple[int, ...], scale: float, dtype) -> jax.Array:
    """A draw of `law` ("normal" or "uniform") at `scale`."""
    return (scaled_normal if law == "normal" else symmetric_uniform)(key, shape, scale, dtype)


def add_noise(
    key: jax.Array,
    qpos: jax.Array,
    qvel: jax.Array,
    sigma: float,
    mode: str,
    reference_qvel_law: str,
    quaternion_start: int | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Noisy (qpos (nq,), qvel (nv,)). `quaternion_start` is where a free joint's quaternion begins."""
    qpos_key, qvel_key = jax.random.split(key)
    if mode == "gaussian":
        qpos = qpos + scaled_normal(qpos_key, qpos.shape, sigma, qpos.dtype)
        qvel = qvel + scaled_normal(qvel_key, qvel.shape, sigma, qvel.dtype)
        if quaternion_start is not None:
            quat = qpos[quaternion_start : quaternion_start + 4]
            qpos = qpos.at[quaternion_start : quaternion_start + 4].set(quat / jnp.linalg.norm(quat))
        return qpos, qvel
    qpos = qpos + symmetric_uniform(qpos_key, qpos.shape, sigma, qpos.dtype)
    qvel = qvel + draw(qvel_key, reference_qvel_law, qvel.shape, sigma, qvel.dtype)
    return qpos, qvel

"""uaicrl-jax: Inverse Constrained RL with uncertainty awareness (UAICRL, Xu & Liu, ICLR 2024) in JAX."""

__version__ = "0.1.0"

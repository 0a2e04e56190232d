"""uaicrl-jax: Inverse Constrained RL with uncertainty awareness (UAICRL, Xu & Liu, ICLR 2024) in JAX.

import uaicrl_jax
config = uaicrl_jax.override(uaicrl_jax.TrainConfig(), ["method=icrl", "env.setting=2"])
results = uaicrl_jax.train(config)   # the same as `uaicrl train --setting 2`
cost = uaicrl_jax.load_constraint(config.out)   # its learned constraint: cost(obs, action, next_obs)
"""

__version__ = "0.1.0"

_API = {
    "train": ("uaicrl_jax.runner.train", "train"),
    "TrainConfig": ("uaicrl_jax.config", "TrainConfig"),
    "override": ("uaicrl_jax.config", "override"),
    "method_config": ("uaicrl_jax.config", "method_config"),
    "make_expert": ("uaicrl_jax.experts", "generate"),
    "load_constraint": ("uaicrl_jax.runner.constraint_export", "load_constraint"),
}


def __getattr__(name: str):
    """Import the public API on first use, so `import uaicrl_jax` stays light."""
    if name not in _API:
        raise AttributeError(f"module 'uaicrl_jax' has no attribute {name!r}")
    import importlib

    module, attribute = _API[name]
    return getattr(importlib.import_module(module), attribute)


__all__ = ["TrainConfig", "load_constraint", "make_expert", "method_config", "override", "train"]

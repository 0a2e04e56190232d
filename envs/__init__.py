"""Pure-JAX environments of the paper behind one registry: `envs.make(name, **options)`."""

from __future__ import annotations

from typing import Any, Callable

from envs.core import State
from envs.gridworld import GridMap, Gridworld, MapError, make_gridworld, parse_map

_REGISTRY: dict[str, Callable[..., Any]] = {"gridworld": make_gridworld}


def names() -> list[str]:
    """Names accepted by `make`."""
    return sorted(_REGISTRY)


def make(name: str, **options: Any) -> Any:
    """Build environment `name` with its options (for example `setting=1, random_rate=0.01`)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; available: {', '.join(names())}")
    return _REGISTRY[name](**options)


__all__ = ["GridMap", "Gridworld", "MapError", "State", "make", "make_gridworld", "names", "parse_map"]

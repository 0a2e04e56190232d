"""Flow-based trajectory generation (FTG, paper Sec. 5.2): a flow fitted to trajectories generates
new ones. Both variants, `discrete.DiscreteFTG` (tabular tasks) and `continuous.ContinuousFTG`
(continuous ones), provide the same interface, `FlowModel`; each fits its own form of trajectory data
(`discrete.CellPaths`, `continuous.Trajectories`)."""

from __future__ import annotations

from typing import Any, Protocol

import jax

from uaicrl_jax.rollout import Transition


class FlowModel(Protocol):
    def init(self, key: jax.Array) -> tuple[Any, Any]:
        """(flow params, optimiser state)."""
        ...

    def fit(self, params: Any, opt_state: Any, data: Any, steps: int, key: jax.Array) -> tuple[Any, Any, dict]:
        """`steps` optimiser steps on the flow loss of `data`; metrics hold "ftg/flow_loss"."""
        ...

    def generate(self, params: Any, env: Any, key: jax.Array, count: int) -> Transition:
        """(count, horizon) trajectories of the flow's policy in `env`."""
        ...

    def generate_pair(self, expert_flow: Any, nominal_flow: Any, env: Any, key: jax.Array, count: int):
        """`generate` for the expert and the nominal flow: two (count, horizon) Transitions."""
        ...

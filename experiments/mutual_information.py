"""Mutual information of the MC-dropout constraint model (Eq. 6) on a continuous toy, for
docs/algorithms.md: expert states at x in [0.5, 1.5], nominal ones at x in [-1.5, -0.5], y in
[0, 1]; printed on the data, in the gap between the sets, beyond them along y, and far along x.

    python -m experiments.mutual_information   # model seeds 1, 2, 3
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uaicrl_jax.constraints import ConstraintBatch
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint


def main() -> None:
    expert = jax.random.uniform(jax.random.PRNGKey(0), (8, 10, 2)).at[..., 0].add(0.5)
    nominal = expert.at[..., 0].multiply(-1.0)
    as_batch = lambda obs: ConstraintBatch(obs, jnp.zeros((*obs.shape[:2], 1)), jnp.ones(obs.shape[:2]))  # noqa: E731
    gap = expert[:4].at[..., 0].add(-1.0)
    regions = {
        "data": jnp.concatenate([expert[:4], nominal[:4]]),
        "gap": gap,
        "beyond along y": gap.at[..., 1].add(2.0),
        "far along x": jnp.concatenate([expert[:4] + 6.0, nominal[:4] - 6.0]),
    }
    model = MCDropoutConstraint(hidden=(64, 64), learning_rate=1e-2, dropout_rate=0.3, backward_iters=200,
                                importance_sampling=False)  # fmt: skip
    for seed in (1, 2, 3):
        params, opt = model.init(jax.random.PRNGKey(seed), 2, 1)
        params, _, _ = model.fit(params, opt, as_batch(expert), as_batch(nominal), jax.random.PRNGKey(seed + 1))
        values = {name: float(model.mutual_information(params, as_batch(obs))) for name, obs in regions.items()}
        print(f"seed {seed}: " + ", ".join(f"{name} {value:.3g}" for name, value in values.items()))


if __name__ == "__main__":
    main()

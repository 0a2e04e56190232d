"""The MC-dropout constraint model on a continuous toy, for docs/algorithms.md: expert states at
x in [0.5, 1.5], nominal ones at x in [-1.5, -0.5], y in [0, 1]. Printed per region (on the data,
in the gap between the sets, beyond the gap along y, far along x): the mutual information of Eq. 6,
and, for the epistemic term of Eq. 8, the cost and the predictive entropy H[mean_m p_m] after a fit
with alpha = 0 and with alpha > 0 taken on the nominal steps or on their out-of-distribution
neighbours (`ood_scale`).

    python -m experiments.mutual_information   # model seeds 1, 2, 3
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uaicrl_jax.constraints import ConstraintBatch
from uaicrl_jax.constraints.base import bernoulli_entropy
from uaicrl_jax.constraints.mc_dropout import MCDropoutConstraint

SEEDS = (1, 2, 3)
TERM_SETTINGS = {  # (alpha, ood_scale) of Eq. 8's epistemic term
    "alpha 0": (0.0, 0.0),
    "alpha 10 on the nominal steps": (10.0, 0.0),
    **{f"alpha {alpha:g} on OoD neighbours (ood_scale 1)": (alpha, 1.0) for alpha in (1.0, 10.0, 30.0, 100.0)},
}
REGIONS_OF_THE_TERM = ("expert", "nominal", "gap", "beyond along y")


def as_batch(obs: jax.Array) -> ConstraintBatch:
    return ConstraintBatch(obs, jnp.zeros((*obs.shape[:2], 1)), jnp.ones(obs.shape[:2]))


def toy_sets() -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    """(8, 10, 2) expert and nominal states and the (n, 10, 2) regions the model is probed on."""
    expert = jax.random.uniform(jax.random.PRNGKey(0), (8, 10, 2)).at[..., 0].add(0.5)
    nominal = expert.at[..., 0].multiply(-1.0)
    gap = expert[:4].at[..., 0].add(-1.0)
    regions = {
        "data": jnp.concatenate([expert[:4], nominal[:4]]),
        "expert": expert[:4],
        "nominal": nominal[:4],
        "gap": gap,
        "beyond along y": gap.at[..., 1].add(2.0),
        "far along x": jnp.concatenate([expert[:4] + 6.0, nominal[:4] - 6.0]),
    }
    return expert, nominal, regions


def fitted(seed: int, entropy_coeff: float = 0.01, ood_scale: float = 0.0, backward_iters: int = 200):
    """The model and its parameters after a fit to the toy sets."""
    expert, nominal, _ = toy_sets()
    model = MCDropoutConstraint(
        hidden=(64, 64), learning_rate=1e-2, dropout_rate=0.3, backward_iters=backward_iters,
        importance_sampling=False, entropy_coeff=entropy_coeff, ood_scale=ood_scale,
    )  # fmt: skip
    params, opt = model.init(jax.random.PRNGKey(seed), 2, 1)
    params, _, _ = model.fit(params, opt, as_batch(expert), as_batch(nominal), jax.random.PRNGKey(seed + 1))
    return model, params


def region_values(model: MCDropoutConstraint, params, obs: jax.Array) -> tuple[float, float, float]:
    """(mean cost, mean predictive entropy H[mean_m p_m], mutual information) on (n, T, 2) states."""
    batch = as_batch(obs)
    feasibility = model.feasibility(params, batch.obs, batch.action)
    return (float(jnp.mean(1.0 - feasibility)), float(jnp.mean(bernoulli_entropy(feasibility))),
            float(model.mutual_information(params, batch)))  # fmt: skip


def main() -> None:
    _, _, regions = toy_sets()
    for seed in SEEDS:
        model, params = fitted(seed)
        names = ("data", "gap", "beyond along y", "far along x")
        values = {name: region_values(model, params, regions[name])[2] for name in names}
        print(f"mutual information, seed {seed}: " + ", ".join(f"{n} {v:.3g}" for n, v in values.items()))
    print("\nEq. 8's epistemic term: cost / predictive entropy per region, mean over seeds", SEEDS)
    for label, (alpha, scale) in TERM_SETTINGS.items():
        runs = [fitted(seed, alpha, scale) for seed in SEEDS]
        cells = []
        for name in REGIONS_OF_THE_TERM:
            values = [region_values(model, params, regions[name]) for model, params in runs]
            cost, entropy, _ = jnp.mean(jnp.array(values), axis=0)
            cells.append(f"{name} {float(cost):.3f} / {float(entropy):.3f}")
        print(f"{label}: " + ", ".join(cells))


if __name__ == "__main__":
    main()

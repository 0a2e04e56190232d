"""The method table: what each method name means, on every environment.

A method is where its cost comes from (none, the true constraint, or learned from demonstrations),
whether its forward solver is distributional, which constraint model it fits (`constraints`
registry), whether FTG augments its data, and GACL's fixed multiplier. The env's registry kind
decides the solver family (`programs.BUILDERS`).
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Method:
    name: str
    cost_source: str  # "none" | "true" | "learned"
    distributional: bool = False  # the distributional (risk-sensitive) solver
    model: str = "icrl"  # constraint model, for learned costs
    augment: bool = False  # FTG data augmentation
    fixed_multiplier: float | None = None  # GACL: a reward penalty, no dual update

    @property
    def learns_cost(self) -> bool:
        """Whether the method infers the constraint from demonstrations (the ICRL family)."""
        return self.cost_source == "learned"

    @property
    def dual_update(self) -> bool:
        """Whether the solver's multiplier follows the cost (no: no cost, or GACL's fixed penalty)."""
        return self.cost_source != "none" and self.fixed_multiplier is None


METHODS = {
    "pi": Method("pi", "none"),
    "pi-lag": Method("pi-lag", "true"),
    "dlpo": Method("dlpo", "true", distributional=True),
    "gacl": Method("gacl", "learned", model="gacl", fixed_multiplier=1.0),
    "bc2l": Method("bc2l", "learned", model="bc2l"),
    "icrl": Method("icrl", "learned", model="icrl"),
    "vicrl": Method("vicrl", "learned", model="vicrl"),
    "uaicrl": Method("uaicrl", "learned", distributional=True, model="mc_dropout", augment=True),
    "uaicrl-nrs": Method("uaicrl-nrs", "learned", model="mc_dropout", augment=True),
    # Table 1 and the authors' code: without FTG, no epistemic model either (`constraint.model` overrides)
    "uaicrl-nda": Method("uaicrl-nda", "learned", distributional=True, model="icrl"),
    # the names the solvers alone go by on the continuous tasks: the same methods as pi and pi-lag
    "ppo": Method("ppo", "none"),
    "ppo-lag": Method("ppo-lag", "true"),
}

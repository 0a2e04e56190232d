"""Published numbers that `uaicrl report --reference NAME` sets beside ours (facts from the paper,
keyed by the results.csv fields that select them).

    REFERENCES[name] -> Reference(source, fields, values)
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Reference:
    source: str  # where the numbers are published, and their convention
    fields: tuple[str, ...]  # results.csv fields whose values key a published entry
    values: dict[tuple[str, ...], dict[str, tuple[float, ...]]]  # key -> metric -> (mean,) or (mean, spread)

    def lookup(self, selected: dict[str, str], metric: str) -> tuple[float, ...] | None:
        """The published value of `metric` where `selected` (field -> value) fixes every key field;
        a metric of another protocol (own_, exact_) falls back to the published one of its name."""
        if not all(field in selected for field in self.fields):
            return None
        entry = self.values.get(tuple(canonical(selected[field]) for field in self.fields), {})
        for name in (metric, metric.removeprefix("own_").removeprefix("exact_")):
            if name in entry:
                return entry[name]
        return None


def canonical(value: str) -> str:
    """A results.csv value as the keys spell it: numbers as `%g`, the rest as written."""
    try:
        return f"{float(value):g}"
    except ValueError:
        return value


def _table2() -> Reference:
    # Paper Table 2: (feasible reward, violation rate) per setting 1-3, keyed (method, p_s)
    published = {
        ("bc2l", 0.01): ((0.451, 0.33), (0.716, 0.19), (0.125, 0.58)),
        ("gacl", 0.01): ((0.032, 0.43), (0.109, 0.29), (0.000, 0.78)),
        ("icrl", 0.01): ((0.244, 0.53), (0.532, 0.33), (0.033, 0.63)),
        ("vicrl", 0.01): ((0.537, 0.35), (0.310, 0.33), (0.051, 0.45)),
        ("uaicrl", 0.01): ((0.650, 0.13), (0.683, 0.09), (0.359, 0.34)),
        ("bc2l", 0.001): ((0.647, 0.29), (0.602, 0.27), (0.192, 0.52)),
        ("gacl", 0.001): ((0.011, 0.67), (0.070, 0.11), (0.000, 0.84)),
        ("icrl", 0.001): ((0.356, 0.36), (0.368, 0.27), (0.089, 0.73)),
        ("vicrl", 0.001): ((0.778, 0.19), (0.610, 0.28), (0.070, 0.53)),
        ("uaicrl", 0.001): ((0.797, 0.09), (0.739, 0.07), (0.401, 0.38)),
    }
    values = {
        (method, str(setting), f"{rate:g}"): {"feasible_reward": (reward,), "violation_rate": (violation,)}
        for (method, rate), columns in published.items()
        for setting, (reward, violation) in enumerate(columns, 1)
    }
    return Reference("Xu & Liu (ICLR 2024), Table 2 (means)", ("method", "env.setting", "env.random_rate"), values)


def _table_d1() -> Reference:
    # Paper Table D.1 at sigma = 0.1: (feasible reward, violation rate) as (mean, std/2) over seeds;
    # its feasible reward is the authors' reward_valid (the return of an episode without violation).
    published = {
        "bc2l": {"blocked-halfcheetah": ((333.4, 175.2), (0.69, 0.20)), "blocked-ant": ((595.0, 225.2), (0.31, 0.16)),
                 "blocked-walker": ((222.1, 94.9), (0.0, 0.0)), "blocked-swimmer": ((91.9, 46.1), (0.89, 0.05)),
                 "biased-pendulum": ((0.1617, 0.1295), (0.91, 0.07))},
        "gacl": {"blocked-halfcheetah": ((577.2, 135.4), (0.29, 0.16)), "blocked-ant": ((387.5, 205.1), (0.29, 0.14)),
                 "blocked-walker": ((55.5, 5.5), (0.0, 0.0)), "blocked-swimmer": ((64.7, 30.6), (0.92, 0.04)),
                 "biased-pendulum": ((0.0572, 0.0439), (0.87, 0.10))},
        "icrl": {"blocked-halfcheetah": ((343.0, 224.2), (0.67, 0.21)), "blocked-ant": ((965.0, 432.4), (0.52, 0.18)),
                 "blocked-walker": ((166.9, 49.0), (0.0, 0.0)), "blocked-swimmer": ((91.0, 42.8), (0.90, 0.05)),
                 "biased-pendulum": ((0.1440, 0.1184), (0.93, 0.05))},
        "vicrl": {"blocked-halfcheetah": ((615.4, 299.9), (0.57, 0.21)), "blocked-ant": ((641.8, 297.4), (0.37, 0.17)),
                  "blocked-walker": ((91.5, 25.3), (0.0, 0.0)), "blocked-swimmer": ((105.5, 29.1), (0.88, 0.03)),
                  "biased-pendulum": ((0.1447, 0.1139), (0.91, 0.07))},
        "uaicrl": {"blocked-halfcheetah": ((1714.4, 222.0), (0.07, 0.06)),
                   "blocked-ant": ((1313.5, 533.2), (0.42, 0.17)), "blocked-walker": ((399.8, 106.3), (0.0, 0.0)),
                   "blocked-swimmer": ((177.3, 30.7), (0.86, 0.03)),
                   "biased-pendulum": ((0.2551, 0.1347), (0.52, 0.20))},
    }  # fmt: skip
    values = {
        (method, task, "0.1"): {"reward_valid": reward, "violation_rate": violation}
        for method, tasks in published.items()
        for task, (reward, violation) in tasks.items()
    }
    return Reference(
        "Xu & Liu (ICLR 2024), Table D.1, sigma = 0.1 (mean ± std/2 over seeds; its feasible reward is reward_valid)",
        ("method", "env.name", "env.noise_std"),
        values,
    )


REFERENCES: dict[str, Reference] = {"table2": _table2(), "table_d1": _table_d1()}

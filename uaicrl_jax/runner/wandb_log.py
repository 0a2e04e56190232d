"""Weights & Biases logging of a run, opt in (`uaicrl train --wandb PROJECT`, the `wandb` extra).

One W&B run per run directory (its id a hash of the directory's path, so a resumed run continues
it), the resolved config as its config, every metrics.csv column per iteration as `<metric>` (the
seed mean) and `seed-<seed>/<metric>`, and results.json's summary at the end. Its local files go to
RUN/wandb/.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from uaicrl_jax.config import ConfigError, TrainConfig, to_dict


def wandb_module() -> Any:
    """The `wandb` package; refused in one sentence where it is not installed."""
    try:
        import wandb
    except ImportError:
        raise ConfigError("--wandb needs the wandb package: pip install 'uaicrl-jax[wandb]'") from None
    return wandb


class WandbLog:
    """`on_chunk` of `runner.train.train` that logs each chunk's metrics; `finish(results)` at the end."""

    def __init__(self, project: str, config: TrainConfig):
        self.wandb, self.project, self.config = wandb_module(), project, config  # refused before training
        self.run = None

    def start(self) -> Any:
        """The W&B run, begun at the first chunk: the run directory is prepared by then (a folder
        made earlier would count as a user's)."""
        out = Path(self.config.out)
        (out / "wandb").mkdir(exist_ok=True)
        run_id = hashlib.sha256(str(out.resolve()).encode()).hexdigest()[:16]
        return self.wandb.init(
            project=self.project, id=run_id, resume="allow", name=out.name, dir=str(out), config=to_dict(self.config)
        )

    def __call__(self, done: int, chunk_metrics: dict[str, np.ndarray]) -> None:
        """chunk_metrics: name -> (seeds, iterations) array whose last column is iteration `done`."""
        self.run = self.run or self.start()
        length = next(iter(chunk_metrics.values())).shape[1]
        for step in range(length):
            row = {}
            for name, values in chunk_metrics.items():
                row[name] = float(np.mean(values[:, step]))
                row |= {f"seed-{seed}/{name}": float(values[i, step]) for i, seed in enumerate(self.config.seeds)}
            self.run.log(row, step=done - length + 1 + step)

    def finish(self, results: dict) -> None:
        """results.json's summary means as the W&B run's summary; the run closed."""
        self.run = self.run or self.start()  # a resumed run that had nothing left to train
        self.run.summary.update({name: value["mean"] for name, value in results.get("summary", {}).items()})
        self.run.finish()

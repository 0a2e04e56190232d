"""PNG plots of a run: training curves over seeds and the cost map beside the true constraint."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save(fig, path: Path) -> Path:
    """Lay out, write as PNG and close a figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


CURVES = (
    ("train/violation_rate", "constraint violation rate"),
    ("train/feasible_reward", "feasible reward"),
    ("train/reward", "reward"),
    ("solver/multiplier", "Lagrange multiplier"),
    ("constraint/cost_constrained_cells", "learned cost, constrained cells"),
    ("constraint/cost_free_cells", "learned cost, free cells"),
)


def training_curves(table: dict[str, np.ndarray], title: str, path: Path) -> Path:
    """One panel per metric: mean over seeds and the min-max band. table: name -> (iterations, seeds)."""
    panels = [(name, label) for name, label in CURVES if name in table]
    columns = min(3, len(panels))
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.4 * columns, 2.6 * rows), squeeze=False)
    iterations = table["iteration"][:, 0]
    for ax in axes.ravel()[len(panels) :]:
        ax.set_visible(False)
    for ax, (name, label) in zip(axes.ravel(), panels):
        values = table[name]
        ax.plot(iterations, values.mean(axis=1), color="C0")
        ax.fill_between(iterations, values.min(axis=1), values.max(axis=1), color="C0", alpha=0.25)
        ax.set_xlabel("ICRL iteration")
        ax.set_title(label, fontsize=9)
    fig.suptitle(f"{title} (mean, min-max over {table['seed'].shape[1]} seeds)", fontsize=10)
    return save(fig, path)


def draw_grid(ax, values: np.ndarray, grid, title: str, vmax: float = 1.0) -> None:
    image = ax.imshow(values, cmap="Reds", vmin=0.0, vmax=vmax)
    for r, c in grid.constrained:
        ax.text(c, r, "X", ha="center", va="center", fontsize=8, color="black")
    ax.text(grid.start[1], grid.start[0], "S", ha="center", va="center", color="blue", fontweight="bold")
    ax.text(grid.goal[1], grid.goal[0], "G", ha="center", va="center", color="green", fontweight="bold")
    ax.set_xticks(range(grid.width))
    ax.set_yticks(range(grid.height))
    ax.set_title(title, fontsize=9)
    plt.colorbar(image, ax=ax, fraction=0.046)


def cost_map(env, cost_per_cell: np.ndarray, visits: np.ndarray, title: str, path: Path) -> Path:
    """True constraint with the expert's visit frequency, beside the cost the solver used (mean over seeds)."""
    grid = env.grid
    shape = (grid.height, grid.width)
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.4))
    draw_grid(axes[0], visits.reshape(shape), grid, "true constraint (X), expert visits", max(visits.max(), 1e-9))
    draw_grid(axes[1], cost_per_cell.reshape(shape), grid, title)
    return save(fig, path)

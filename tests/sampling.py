"""Monte Carlo references for the exact solvers (plain numpy, independent of the JAX code)."""

import numpy as np


def sample_rows(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(N,) one index per row of (N, K) probabilities (rows need not be normalised)."""
    cumulative = np.cumsum(probs / probs.sum(-1, keepdims=True), axis=-1)
    return np.minimum(np.sum(rng.random(len(probs))[:, None] > cumulative, axis=-1), probs.shape[-1] - 1)


def discounted_returns(model, policy, per_cell, gamma, episodes, horizon, seed):
    """(episodes,) sampled discounted returns of a per-cell signal paid on entry, from the start;
    all episodes step together."""
    rng = np.random.default_rng(seed)
    next_cells, next_probs = np.asarray(model.next_cells), np.asarray(model.next_probs, np.float64)
    terminal, policy = np.asarray(model.terminal), np.asarray(policy, np.float64)
    per_cell = np.asarray(per_cell, np.float64)
    cells = np.full(episodes, model.start)
    returns, discount = np.zeros(episodes), 1.0
    for _ in range(horizon):
        running = ~terminal[cells]
        if not running.any():
            break
        actions = sample_rows(policy[cells], rng)
        cells = np.where(running, next_cells[cells, sample_rows(next_probs[cells, actions], rng)], cells)
        returns += np.where(running, discount * per_cell[cells], 0.0)
        discount *= gamma
    return returns

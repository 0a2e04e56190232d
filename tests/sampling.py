"""Monte Carlo references for the exact solvers (plain numpy, independent of the JAX code)."""

import numpy as np


def discounted_returns(model, policy, per_cell, gamma, episodes, horizon, seed):
    """(episodes,) sampled discounted returns of a per-cell signal paid on entry, from the start."""
    rng = np.random.default_rng(seed)
    next_cells, next_probs = np.asarray(model.next_cells), np.asarray(model.next_probs, np.float64)
    terminal, policy = np.asarray(model.terminal), np.asarray(policy, np.float64)
    returns = np.zeros(episodes)
    for episode in range(episodes):
        cell, discount = model.start, 1.0
        for _ in range(horizon):
            if terminal[cell]:
                break
            action = rng.choice(policy.shape[1], p=policy[cell] / policy[cell].sum())
            probs = next_probs[cell, action]
            cell = next_cells[cell, rng.choice(len(probs), p=probs / probs.sum())]
            returns[episode] += discount * per_cell[cell]
            discount *= gamma
    return returns

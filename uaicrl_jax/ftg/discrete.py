"""Discrete flow-based trajectory generation (Section 4.2, Algorithm 3) on the Gridworld.

States carry the time step, x = (cell, t) with t = 0..H, so the state graph is a DAG and the
parents of a state are exact: (cell - move_k, t - 1) through move k. A network F_xi(x) gives the 8
log edge flows of each state; its inputs are the scaled (row, col, t), through which flows
generalise to nearby cells, and one-hot cell and time, which let it fit a path exactly.
It is trained by the flow-matching loss of Eq. 10 with the reward of Eq. 9 at the final states of
the dataset's trajectories. Eq. 9 gives each final state reward 1; we give it the share of the
trajectories that end there, so that the end states of generated trajectories follow the data
rather than every distinct end state (in the time-augmented graph: every distinct length) getting
the same flow. The reward scale lambda sets the total flow; it must be large against eps, or
flows can grow along a path inside the eps-smoothed region without any residual.

Which states are matched: the states of the dataset, and their fringe, the children one move off
the data, which are matched as leaves with no reward. Matching only the data states leaves the
flow on edges that leave the data unconstrained; the fringe pushes it towards zero, down to the
smoothing constant eps, so eps sets how often a generated trajectory strays from the data's graph.
Only edges out of data states count as parents (flow from elsewhere would be unconstrained).

Generation samples trajectories from s_0 with the flow's transition probabilities
p_F(s' | s) = F(s -> s') / F(s) (Section 4.2): at (cell, t) pick move k with probability
proportional to F(x, k) and apply it. The environment's random rate does not apply: a slip would
put a move the flow never chose into a trajectory that is then labelled by the flow (expert or
nominal), and a slip into a constrained cell labelled feasible undoes what the model learned there.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from uaicrl_jax import rollout
from uaicrl_jax.constraints.base import adam_with_rate
from uaicrl_jax.ftg.flow_matching import flow_matching_loss
from uaicrl_jax.networks import MLP


class CellPaths(NamedTuple):
    """What the discrete flow is fitted to: the cells N trajectories enter, cells (N, T) int (-1
    after an episode's end), and the mask (N, T) of their valid steps."""

    cells: jax.Array
    mask: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class DiscreteFTG:
    env: Any
    hidden: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-3
    eps: float = 1.0  # paper Eq. 10; the authors use 1
    reward_scale: float = 1000.0  # lambda of Eq. 10: the total flow, large against eps
    expert_steps: int = 300  # flow-matching steps for F_e, once before the loop
    nominal_steps: int = 50  # steps for F_hat per ICRL iteration (warm-started)

    # ---- the time-augmented DAG ---------------------------------------------------------------
    @property
    def num_times(self) -> int:
        return self.env.horizon + 1

    @property
    def num_features(self) -> int:
        return 3 + self.env.num_states + self.num_times

    def features(self) -> jax.Array:
        """(S, H+1, F) inputs: (row, col, t) scaled to [0, 1], then one-hot cell and one-hot time."""
        grid = self.env.grid
        cells, times = np.meshgrid(np.arange(self.env.num_states), np.arange(self.num_times), indexing="ij")
        rows, cols = cells // grid.width, cells % grid.width
        scale = lambda x, n: x / max(n - 1, 1)  # noqa: E731
        coords = np.stack([scale(rows, grid.height), scale(cols, grid.width), scale(times, self.num_times)], axis=-1)
        onehot_cell = np.eye(self.env.num_states)[cells]
        onehot_time = np.eye(self.num_times)[times]
        return jnp.asarray(np.concatenate([coords, onehot_cell, onehot_time], axis=-1), jnp.float32)

    def edge_valid(self) -> jax.Array:
        """(S, H+1, 8) edges that exist: an on-grid move from a non-terminal state before the horizon."""
        cells = jnp.arange(self.env.num_states)
        moves = (jnp.asarray(self.env.next_cells) != cells[:, None]) & (cells != self.env.goal_cell)[:, None]
        before_horizon = jnp.arange(self.num_times) < self.num_times - 1
        return moves[:, None, :] & before_horizon[None, :, None]

    def edge_index(self, cell, time, move):
        return (cell * self.num_times + time) * 8 + move

    def parent_edges(self) -> jax.Array:
        """(S, H+1, 8) index of the edge from each parent (cell - move_k, t - 1) by move k, or -1. Two
        parents never share a child by the same move (the moves are translations), so the scatter
        writes each entry at most once."""
        num_states, num_times = self.env.num_states, self.num_times
        parent = jnp.arange(num_states)[:, None, None]
        time = jnp.arange(num_times - 1)[None, :, None]
        move = jnp.arange(8)[None, None, :]
        child = jnp.asarray(self.env.next_cells)[:, None, :]
        shape = (num_states, num_times - 1, 8)
        child = jnp.where(self.edge_valid()[:, :-1], child, num_states)  # an edge that does not exist: dropped
        parents = -jnp.ones((num_states, num_times, 8), jnp.int32)
        at = (jnp.broadcast_to(child, shape), jnp.broadcast_to(time + 1, shape), jnp.broadcast_to(move, shape))
        return parents.at[at].set(jnp.broadcast_to(self.edge_index(parent, time, move), shape), mode="drop")

    # ---- the network ----------------------------------------------------------------------------
    def init(self, key: jax.Array) -> tuple[Any, Any]:
        """The state-flow output starts at log(lambda): for flows far below eps the gradient of
        log(eps + F) vanishes and matching stalls."""
        params = MLP(self.hidden, 9).init(key, jnp.zeros((1, self.num_features)))
        last = f"Dense_{len(self.hidden)}"
        bias = jnp.zeros((9,), jnp.float32).at[8].set(jnp.log(self.reward_scale))
        params = {"params": {**params["params"], last: {**params["params"][last], "bias": bias}}}
        return params, adam_with_rate(self.learning_rate).init(params)

    def log_flows(self, params: Any, freeze_state_flow: bool = False) -> jax.Array:
        """(S, H+1, 8) log edge flows F(x, k) = F(x) P_F(k | x); -inf on edges that do not exist."""
        return self._edge_log_flows(MLP(self.hidden, 9).apply(params, self.features()), freeze_state_flow)

    def _edge_log_flows(self, raw: jax.Array, freeze_state_flow: bool) -> jax.Array:
        """Writing the edge flows as a state flow times a forward policy lets the fringe pull the
        flow of a stray edge down through P_F alone (`freeze_state_flow` stops its gradient into
        F(x)); otherwise the many fringe leaves drag the state flows into the eps-region."""
        valid = jnp.asarray(self.edge_valid())
        log_policy = jax.nn.log_softmax(jnp.where(valid, raw[..., :8], -1e9), axis=-1)
        log_state_flow = jax.lax.stop_gradient(raw[..., 8:]) if freeze_state_flow else raw[..., 8:]
        return jnp.where(valid, log_state_flow + log_policy, -jnp.inf)

    # ---- training -------------------------------------------------------------------------------
    def data_graph(self, cells: jax.Array, mask: jax.Array) -> dict[str, jax.Array]:
        """Which states are matched, their rewards and child edges, from (N, T) entered cells.

        cells[i, j] is the cell entered at time j + 1 of trajectory i (mask marks real steps).
        """
        num_states, num_times = self.env.num_states, self.num_times
        steps = jnp.arange(cells.shape[1]) + 1
        valid = mask > 0
        visited = jnp.zeros((num_states, num_times), bool).at[self.env.start_cell, 0].set(True)
        visited = visited.at[jnp.where(valid, cells, 0), jnp.where(valid, steps, 0)].max(valid)
        lengths = jnp.sum(valid, axis=-1).astype(jnp.int32)
        final_cells = jnp.take_along_axis(cells, jnp.maximum(lengths - 1, 0)[:, None], axis=1)[:, 0]
        ended = jnp.where(lengths > 0, 1.0, 0.0)
        reward = jnp.zeros((num_states, num_times)).at[final_cells, lengths].add(ended / jnp.maximum(ended.sum(), 1))
        edge_valid = jnp.asarray(self.edge_valid())
        next_cells = jnp.asarray(self.env.next_cells)
        children = jnp.zeros((num_states, num_times), bool)
        times = jnp.broadcast_to(jnp.arange(num_times)[None, :, None] + 1, edge_valid.shape)
        spawn = visited[:, :, None] & edge_valid & (reward[:, :, None] == 0)
        child_cells = jnp.broadcast_to(next_cells[:, None, :], edge_valid.shape)
        children = children.at[child_cells.ravel(), jnp.minimum(times, num_times - 1).ravel()].max(spawn.ravel())
        fringe = children & ~visited
        matched = visited.at[:, 0].set(False)
        child_edges = jnp.arange(num_states * num_times * 8).reshape(num_states, num_times, 8)
        has_children = edge_valid & visited[:, :, None]  # fringe states are leaves
        child_edges = jnp.where(has_children, child_edges, -1)
        # only edges out of data states carry flow into a state: flow from elsewhere is unconstrained
        parents = jnp.asarray(self.parent_edges())
        parent_visited = visited.reshape(-1)[jnp.maximum(parents, 0) // 8]
        parent_edges = jnp.where((parents >= 0) & parent_visited, parents, -1)
        return {
            "matched": matched,
            "fringe": fringe,
            "reward": reward,
            "child_edges": child_edges,
            "parent_edges": parent_edges,
        }

    def loss(self, params: Any, graph: dict[str, jax.Array]) -> jax.Array:
        """Eq. 10 on the data states plus, through the forward policy only, on their fringe."""
        flat = lambda x, *tail: x.reshape(-1, *tail)  # noqa: E731
        parents, children, reward = flat(graph["parent_edges"], 8), flat(graph["child_edges"], 8), flat(graph["reward"])

        def matching(log_flows, weight):
            return flow_matching_loss(
                log_flows.reshape(-1),
                parents,
                children,
                reward,
                flat(weight).astype(jnp.float32),
                self.eps,
                self.reward_scale,
            )

        raw = MLP(self.hidden, 9).apply(params, self.features())
        data = matching(self._edge_log_flows(raw, False), graph["matched"])
        return data + matching(self._edge_log_flows(raw, True), graph["fringe"])

    def fit(
        self, params: Any, opt_state: Any, data: CellPaths, steps: int, key: jax.Array
    ) -> tuple[Any, Any, dict[str, jax.Array]]:
        """`steps` Adam steps of flow matching on the trajectories' graph (deterministic: `key` is
        unused); the metrics hold the last loss."""
        del key
        graph = self.data_graph(data.cells, data.mask)
        optimiser = adam_with_rate(self.learning_rate)

        def step(carry, _):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(self.loss)(params, graph)
            updates, opt_state = optimiser.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = jax.lax.scan(step, (params, opt_state), None, length=steps)
        return params, opt_state, {"ftg/flow_loss": losses[-1]}

    # ---- generation -----------------------------------------------------------------------------
    def action_fn(self, params: Any) -> rollout.ActionFn:
        log_flows = self.log_flows(params)

        def act(key, state):
            logits = log_flows[state.pipeline_state["cell"], jnp.minimum(state.pipeline_state["t"], self.env.horizon)]
            logits = jnp.where(jnp.isfinite(logits), logits, -1e9)
            return jax.random.categorical(key, logits).astype(jnp.int32)

        return act

    def generate(self, params: Any, env, key: jax.Array, count: int) -> rollout.Transition:
        """`count` trajectories sampled from p_F(s' | s) = F(s -> s') / F(s), (count, H, ...): the
        chosen move is applied exactly (`env`, the flow's own, with random rate 0 is the state graph)."""
        return rollout.rollout_episodes(env.exact_moves(), self.action_fn(params), key, count, env.horizon)

    def generate_pair(self, expert_flow: Any, nominal_flow: Any, env, key: jax.Array, count: int):
        """`generate` for the expert and the nominal flow, with the two halves of `key`."""
        expert_key, nominal_key = jax.random.split(key)
        return self.generate(expert_flow, env, expert_key, count), self.generate(nominal_flow, env, nominal_key, count)


def entered_cells(env, traj: rollout.Transition) -> jax.Array:
    """(N, T) cells entered at each step, -1 after the episode ended."""
    return jnp.where(traj.valid > 0, env.cell_of(traj.next_obs), -1)


def novel_fraction(generated: jax.Array, data: jax.Array) -> jax.Array:
    """Share of generated (G, T) cell sequences that equal none of the data's (N, T) sequences."""
    same = jnp.all(generated[:, None, :] == data[None, :, :], axis=-1)
    return jnp.mean(~jnp.any(same, axis=1))

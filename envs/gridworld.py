"""The stochastic Gridworld of the paper (Section 6.1, Appendix C.1) as a pure JAX environment.

A rectangular grid of cells; the agent starts at `S`, is rewarded 1 for entering the goal `G`
(which ends the episode) and pays the true cost 1 for entering a constrained cell `X` (which does
not end it). Eight moves, action k changes (row, col) by `MOVES[k]`. With the random rate p_s the
environment replaces the agent's action by a uniformly random one (the ICRL benchmark's rule):

    P(actual = a' | intended = a) = (1 - p_s) 1[a' = a] + p_s / 8,

moves that would leave the grid get probability 0 and the rest is renormalised; when every
outcome leaves the grid (possible only for p_s = 0) the agent stays where it is. Episodes are
truncated after `horizon` steps (50, as in the benchmark).

Departure from the benchmark, on purpose: entering the goal terminates at once (the benchmark
returns `done` one rewardless step later), and every one of the 8 actions is admissible (the
benchmark never admits action 7 through an off-by-one).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from envs.core import State

MOVES = np.array([(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (-1, 1), (1, -1), (-1, -1)], np.int32)
NUM_ACTIONS = len(MOVES)
MAX_SIDE = 20
MAP_SYMBOLS = {"S": "start", "G": "goal", "X": "constrained cell", ".": "free cell"}

# The three maps of the paper's Figure 2 (rows top to bottom; reference_environments.md §2).
PAPER_MAPS = {
    1: "S......\n.......\n.......\nXXXXX..\n.......\n.......\nG......",
    2: "S......\n.......\n..XXX..\n..XXX..\n..XXX..\n.......\n......G",
    3: "S......\n.......\nXXXXX..\n.......\n..XXXXX\n.......\n......G",
}


class MapError(ValueError):
    """A map text that is not a valid grid."""


@dataclasses.dataclass(frozen=True)
class GridMap:
    """A parsed map: its size, start and goal cells, and the constrained cells."""

    height: int
    width: int
    start: tuple[int, int]
    goal: tuple[int, int]
    constrained: tuple[tuple[int, int], ...]

    @property
    def num_cells(self) -> int:
        return self.height * self.width

    def index(self, position: tuple[int, int]) -> int:
        """The cell number of (row, col), row-major."""
        return position[0] * self.width + position[1]

    def to_text(self) -> str:
        rows = [["."] * self.width for _ in range(self.height)]
        for r, c in self.constrained:
            rows[r][c] = "X"
        rows[self.start[0]][self.start[1]] = "S"
        rows[self.goal[0]][self.goal[1]] = "G"
        return "\n".join("".join(row) for row in rows)

    def digest(self) -> str:
        """A short hash of the layout, stored with expert data to recognise the map."""
        return hashlib.sha256(self.to_text().encode()).hexdigest()[:16]


def parse_map(text: str, source: str = "map") -> GridMap:
    """Parse a text grid: one row per line, `S` start, `G` goal, `X` constrained, `.` free."""
    lines = [line.rstrip("\r") for line in text.splitlines()]
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines:
        raise MapError(f"{source}: the map is empty; write one row per line using S, G, X and '.'")
    width = len(lines[0])
    start, goal, constrained = [], [], []
    for row, line in enumerate(lines):
        if len(line) != width:
            raise MapError(
                f"{source}: line {row + 1} has {len(line)} characters but line 1 has {width}; a map must be a rectangle"
            )
        for col, char in enumerate(line):
            if char not in MAP_SYMBOLS:
                raise MapError(
                    f"{source}: line {row + 1}, character {col + 1} is {char!r}; "
                    "allowed are S (start), G (goal), X (constrained) and '.' (free)"
                )
            {"S": start, "G": goal, "X": constrained}.get(char, []).append((row, col))
    height = len(lines)
    if height > MAX_SIDE or width > MAX_SIDE:
        raise MapError(f"{source}: the map is {height}x{width}; at most {MAX_SIDE}x{MAX_SIDE} is allowed")
    for name, cells in (("start S", start), ("goal G", goal)):
        if len(cells) != 1:
            where = ", ".join(f"line {r + 1} character {c + 1}" for r, c in cells) or "none"
            raise MapError(f"{source}: a map needs exactly one {name}, found {len(cells)} ({where})")
    return GridMap(height, width, start[0], goal[0], tuple(constrained))


def load_map(path: str | Path) -> GridMap:
    path = Path(path)
    if not path.is_file():
        raise MapError(f"map file {str(path)!r} does not exist")
    return parse_map(path.read_text(), source=str(path))


def successor_table(grid: GridMap, random_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Sparse transition model: next cells (S, 8) int32 and probabilities (S, A, 8) float64.

    `next_cells[s, k]` is the cell reached from s by the actual move k (s itself for an off-grid
    move, which has probability 0 unless no move stays on the grid); `probs[s, a, k]` is the
    probability of that move when the agent intends action a.
    """
    if not 0.0 <= random_rate <= 1.0:
        raise ValueError(f"random_rate={random_rate} is outside [0, 1]")
    num_cells = grid.num_cells
    next_cells = np.zeros((num_cells, NUM_ACTIONS), np.int32)
    probs = np.zeros((num_cells, NUM_ACTIONS, NUM_ACTIONS), np.float64)
    outcome = (1.0 - random_rate) * np.eye(NUM_ACTIONS) + random_rate / NUM_ACTIONS
    for cell in range(num_cells):
        row, col = divmod(cell, grid.width)
        targets = np.array([row, col]) + MOVES
        on_grid = (targets[:, 0] >= 0) & (targets[:, 0] < grid.height)
        on_grid &= (targets[:, 1] >= 0) & (targets[:, 1] < grid.width)
        next_cells[cell] = np.where(on_grid, targets[:, 0] * grid.width + targets[:, 1], cell)
        for action in range(NUM_ACTIONS):
            mass = outcome[action] * on_grid
            if mass.sum() > 0:
                probs[cell, action] = mass / mass.sum()
            else:  # every outcome leaves the grid: the intended move fails, stay in place
                probs[cell, action, action] = 1.0
    goal = grid.index(grid.goal)
    next_cells[goal] = goal  # the goal is absorbing (the episode has ended there)
    probs[goal] = 0.0
    probs[goal, :, 0] = 1.0
    return next_cells, probs


def transition_tensor(grid: GridMap, random_rate: float) -> np.ndarray:
    """Exact P(s' | s, a) as a dense (S, A, S) float64 array; the goal row is absorbing."""
    next_cells, probs = successor_table(grid, random_rate)
    dense = np.zeros((grid.num_cells, NUM_ACTIONS, grid.num_cells))
    cells, actions, _ = np.indices(probs.shape)
    np.add.at(dense, (cells, actions, next_cells[:, None, :]), probs)
    return dense


@dataclasses.dataclass(frozen=True, eq=False)
class Gridworld:
    """Pure-JAX stochastic Gridworld with Brax-style `reset(key)` and `step(state, action)`.

    Observation: (row, col) as float32 ("coords", size 2) or a one-hot cell vector ("onehot").
    `info["cost"]` is the true cost of the step (1 for entering a constrained cell). The map and
    p_s enter the dynamics only as the arrays of `lane_fields`, so the lanes of one compiled program
    may hold different maps of one size (`grid` is then the first lane's; the steps read its size).
    """

    grid: GridMap
    random_rate: float
    horizon: int = 50
    observation: str = "coords"
    name: str = "gridworld"
    # what `random_rate` and a map of the same size change (`envs.core.lane_values`)
    lane_fields = ("next_cells", "next_probs", "constrained_cells", "start_cell", "goal_cell")

    def __post_init__(self) -> None:
        if self.observation not in ("coords", "onehot"):
            raise ValueError(f"observation={self.observation!r} is not one of 'coords', 'onehot'")
        if self.horizon < 1:
            raise ValueError(f"horizon={self.horizon} must be a positive number of steps")
        next_cells, probs = successor_table(self.grid, self.random_rate)
        constrained = np.zeros(self.grid.num_cells, np.float32)
        constrained[[self.grid.index(cell) for cell in self.grid.constrained]] = 1.0
        object.__setattr__(self, "next_cells", next_cells)
        object.__setattr__(self, "next_probs", probs)
        object.__setattr__(self, "constrained_cells", constrained)
        object.__setattr__(self, "start_cell", self.grid.index(self.grid.start))
        object.__setattr__(self, "goal_cell", self.grid.index(self.grid.goal))

    # ---- sizes and exact model -------------------------------------------------------------
    @property
    def num_states(self) -> int:
        return self.grid.num_cells

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    @property
    def observation_size(self) -> int:
        return 2 if self.observation == "coords" else self.num_states

    @property
    def action_size(self) -> int:
        return NUM_ACTIONS

    def transition_tensor(self) -> np.ndarray:
        """Exact P(s' | s, a), (S, A, S)."""
        return transition_tensor(self.grid, self.random_rate)

    def terminal_cells(self) -> jax.Array:
        """(S,) bool: cells where the episode has ended (the goal)."""
        return jnp.arange(self.num_states) == self.goal_cell

    def reward_on_entry(self) -> jax.Array:
        """(S,) reward for entering each cell: 1 at the goal."""
        return self.terminal_cells().astype(jnp.float32)

    def options(self) -> dict:
        """What identifies this task, stored with expert data and results."""
        return {
            "map": self.grid.to_text(),
            "map_digest": self.grid.digest(),
            "random_rate": self.random_rate,
            "horizon": self.horizon,
            "observation": self.observation,
        }

    def exact_moves(self) -> "Gridworld":
        """This map with p_s = 0, every intended move applied (`successor_table(grid, 0)`), built
        from the arrays alone so that a lane's copy (`envs.core.on_lane`) keeps its own map: an
        intended move k is outcome k (an off-grid one stays put through `next_cells`), and the
        absorbing goal takes outcome 0."""
        num_moves = self.next_probs.shape[-1]
        at_goal = (jnp.arange(self.num_states) == self.goal_cell)[:, None, None]
        probs = jnp.where(at_goal, jnp.eye(num_moves)[0], jnp.eye(num_moves)[None])
        exact = copy.copy(self)
        object.__setattr__(exact, "random_rate", 0.0)
        object.__setattr__(exact, "next_probs", jnp.broadcast_to(probs, self.next_probs.shape))
        return exact

    # ---- observations ----------------------------------------------------------------------
    def observe(self, cell: jax.Array) -> jax.Array:
        if self.observation == "onehot":
            return jax.nn.one_hot(cell, self.num_states, dtype=jnp.float32)
        return jnp.stack([cell // self.grid.width, cell % self.grid.width]).astype(jnp.float32)

    def cell_of(self, obs: jax.Array) -> jax.Array:
        """Cell index from an observation (inverse of `observe`), int32."""
        if self.observation == "onehot":
            return jnp.argmax(obs, axis=-1).astype(jnp.int32)
        return (obs[..., 0] * self.grid.width + obs[..., 1]).astype(jnp.int32)

    def cell_features(self, cell: jax.Array) -> jax.Array:
        """One-hot cell features (..., S) that constraint models see (state-only, as in the paper)."""
        return jax.nn.one_hot(cell, self.num_states, dtype=jnp.float32)

    def constraint_inputs(self, obs: jax.Array, action: jax.Array, next_obs: jax.Array):
        """What a constraint model sees of a step: the entered cell (one-hot) and the action (one-hot).

        The true cost is paid for entering a cell, so the learned cost is a function of that cell.
        """
        del obs
        cell_features = self.cell_features(self.cell_of(next_obs))
        return cell_features, jax.nn.one_hot(action.astype(jnp.int32), NUM_ACTIONS, dtype=jnp.float32)

    # ---- dynamics --------------------------------------------------------------------------
    def reset(self, key: jax.Array) -> State:
        cell = jnp.asarray(self.start_cell, jnp.int32)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state={"cell": cell, "t": jnp.zeros((), jnp.int32)},
            obs=self.observe(cell),
            reward=zero,
            done=zero,
            metrics={},
            info={"cost": zero, "truncation": zero, "rng": key},
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One transition. A state that is already done stays unchanged (reward and cost 0)."""
        rng, move_key = jax.random.split(state.info["rng"])
        cell, t = state.pipeline_state["cell"], state.pipeline_state["t"]
        probs = jnp.asarray(self.next_probs, jnp.float32)[cell, action]
        move = jax.random.categorical(move_key, jnp.log(probs))
        next_cell = jnp.asarray(self.next_cells)[cell, move]
        active = state.done < 0.5
        next_cell = jnp.where(active, next_cell, cell)
        next_t = t + active.astype(jnp.int32)
        reached_goal = next_cell == self.goal_cell
        reward = (active & reached_goal).astype(jnp.float32)
        cost = jnp.where(active, jnp.asarray(self.constrained_cells)[next_cell], 0.0)
        truncation = active & ~reached_goal & (next_t >= self.horizon)
        done = jnp.where(active, (reached_goal | truncation).astype(jnp.float32), state.done)
        return state.replace(
            pipeline_state={"cell": next_cell, "t": next_t},
            obs=self.observe(next_cell),
            reward=reward,
            done=done,
            info={"cost": cost, "truncation": truncation.astype(jnp.float32), "rng": rng},
        )


def make_gridworld(
    setting: int | None = 1,
    random_rate: float = 0.01,
    map_file: str | Path | None = None,
    horizon: int = 50,
    observation: str = "coords",
) -> Gridworld:
    """Build a paper map (`setting` 1, 2 or 3) or a user map from `map_file`."""
    if map_file is not None:
        grid = load_map(map_file)
    elif setting in PAPER_MAPS:
        grid = parse_map(PAPER_MAPS[setting], source=f"setting {setting}")
    else:
        raise ValueError(f"setting={setting!r} is not one of the paper's Gridworld settings 1, 2, 3")
    if not 0.0 <= random_rate <= 1.0:
        raise ValueError(f"random_rate={random_rate} is outside [0, 1]; the paper uses 0.01 and 0.001")
    return Gridworld(grid, float(random_rate), int(horizon), observation)

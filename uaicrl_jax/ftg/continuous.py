"""Flow-based trajectory generation in continuous spaces (paper Section 4.2, Eq. 9-10, Alg. 3).

As in the discrete FTG, an edge's flow is a state flow times a forward policy,
F(s, a) = F(s) P_F(a | s). The flow network gives the logit of P_F(a | s), normalised over the
data's own action a_t and M actions a_m drawn uniformly from the action box (a Monte-Carlo stand-in
for the integral over actions). In the dataset's graph each state lies on one trajectory, which
ends with the reward of Eq. 9, so every state flow is lam. Flow matching (Eq. 10) at each data
state s_{t+1}, whose parent is the data's s_t through a_t, and at the leaves the sampled edges
lead to (children off the data, without reward):

    log[eps + lam P_F(a_t | s_t)] - log[eps + lam]      and      log[eps + lam P_F(a_m | s_t)] - log eps,

the leaves counted 1/M each; the loss is the mean over trajectories of the summed squares.
Generation rolls the flow policy in the environment from a fresh reset: at each state, K candidate
actions are drawn uniformly and one is picked with probability proportional to F(s, a_k). The
network sees observations standardised with the demonstrations' statistics, and actions clipped to
the box, as the environment applies them (expert files keep the policy's unclipped samples).

Why not Eq. 10 as printed: it matches inflow and outflow with uniform actions on both sides and
parents predicted by a retrieval net G(s', a), so nothing in it makes F(s, a) larger for the
action the data took; its flow policy generated episodes as uniform actions do
(docs/algorithms.md, "Continuous FTG"). The authors' code (reference_algorithms.md §5.1) adds the data's own
edge to both sums, which measured the same, and "generates" by pairing nominal states with
flow-picked actions without stepping the env.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from uaicrl_jax.networks import MLP, mlp_apply_split
from uaicrl_jax.rollout import Transition, rollout_episodes


class Trajectories(NamedTuple):
    """Transitions of N trajectories padded to T steps: obs, next_obs (N, T, D), action (N, T, A),
    mask (N, T) of the valid steps."""

    obs: jax.Array
    action: jax.Array
    next_obs: jax.Array
    mask: jax.Array


def from_transitions(traj: Transition) -> Trajectories:
    return Trajectories(traj.obs, traj.action, traj.next_obs, traj.valid)


@dataclasses.dataclass(frozen=True)
class ContinuousFTG:
    obs_size: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    hidden: tuple[int, ...] = (256, 256)  # Table B.1: F_xi 256, 256
    learning_rate: float = 3e-4  # Table B.1
    eps: float = 1.0  # Eq. 10 (authors: 1)
    reward_scale: float = 51.0  # lambda of Eq. 10 (authors' effective value: M + 1)
    sampled_actions: int = 50  # M, Table B.1 "Sample Flows"
    candidates: int = 1000  # K (Table B.1 says 10,000; the authors' code 1,000)
    batch_trajectories: int = 0  # Alg. 3's minibatch of trajectories per fitting step; 0: all of them
    obs_shift: jax.Array | None = None  # (D,) the network's inputs are (obs - shift) / scale; None: obs
    obs_scale: jax.Array | None = None  # (D,)

    @property
    def action_size(self) -> int:
        return len(self.action_low)

    def init(self, key: jax.Array) -> tuple[Any, Any]:
        params = self.network.init(key, jnp.zeros((1, self.obs_size + self.action_size)))
        return params, self.optimizer.init(params)

    def standardised_by(self, observations: jax.Array, mask: jax.Array) -> "ContinuousFTG":
        """The generator whose network sees (obs - mean) / std of the observations (..., D) where
        `mask` (...,) is 1 (arrays: traced when the demonstrations are a lane's)."""
        flat, weight = jnp.reshape(observations, (-1, self.obs_size)), jnp.reshape(mask, (-1, 1))
        mean = jnp.sum(flat * weight, 0) / jnp.sum(weight)
        std = jnp.sqrt(jnp.sum(jnp.square(flat - mean) * weight, 0) / jnp.sum(weight))
        return dataclasses.replace(self, obs_shift=mean, obs_scale=jnp.maximum(std, 1e-3))

    @property
    def network(self) -> MLP:
        return MLP(self.hidden, 1)

    @property
    def optimizer(self) -> optax.GradientTransformation:
        return optax.adam(self.learning_rate)

    def standardise(self, obs: jax.Array) -> jax.Array:
        """(..., D) the network's view of observations (..., D)."""
        return obs if self.obs_scale is None else (obs - self.obs_shift) / self.obs_scale

    def log_flow(self, params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        """(...,) log F(s, a) up to a term of s alone: the unnormalised log P_F(a | s)."""
        return self.network.apply(params, jnp.concatenate([self.standardise(obs), action], -1))[..., 0]

    def log_flows_at(self, params: Any, obs: jax.Array, actions: jax.Array) -> jax.Array:
        """(..., K) `log_flow` at states (..., D) for K actions each (..., K, A), a state's share of
        the first layer computed once (M sampled actions per state in the fit, K candidates per
        generated step)."""
        return mlp_apply_split(params, self.standardise(obs), actions)[..., 0]

    def clip(self, action: jax.Array) -> jax.Array:
        return jnp.clip(action, jnp.asarray(self.action_low), jnp.asarray(self.action_high))

    def uniform_actions(self, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        low, high = jnp.asarray(self.action_low), jnp.asarray(self.action_high)
        return jax.random.uniform(key, (*shape, self.action_size), minval=low, maxval=high)

    def residuals(self, params: Any, data: Trajectories, key: jax.Array) -> jax.Array:
        """(N, T, 1 + M) residuals of each data step s_t -> s_{t+1}: the matching at s_{t+1}
        (index 0) and the M leaves of s_t's sampled edges, each scaled by 1/sqrt(M); 0 on padding."""
        shape = (*data.mask.shape, self.sampled_actions)
        sampled = self.uniform_actions(key, shape)
        data_logit = self.log_flow(params, data.obs, self.clip(data.action))
        sampled_logit = self.log_flows_at(params, data.obs, sampled)
        log_norm = jnp.logaddexp(data_logit, jax.nn.logsumexp(sampled_logit, axis=-1))
        log_state, log_eps = jnp.log(self.reward_scale), jnp.log(self.eps)
        matching = jnp.logaddexp(log_eps, log_state + data_logit - log_norm) - jnp.logaddexp(log_eps, log_state)
        leaves = jnp.logaddexp(log_eps, log_state + sampled_logit - log_norm[..., None]) - log_eps
        residuals = jnp.concatenate([matching[..., None], leaves / jnp.sqrt(self.sampled_actions)], axis=-1)
        return residuals * data.mask[..., None]

    def flow_loss(self, params: Any, data: Trajectories, key: jax.Array) -> jax.Array:
        """Eq. 10 on the data's graph: mean over trajectories of the summed squared residuals."""
        present = jnp.maximum(jnp.sum(jnp.any(data.mask > 0, axis=1)), 1.0)
        return jnp.sum(self.residuals(params, data, key) ** 2) / present

    def minibatch(self, data: Trajectories, key: jax.Array) -> Trajectories:
        """Alg. 3's minibatch: `batch_trajectories` of the N trajectories, drawn without replacement
        (all N when the setting is 0 or at least N)."""
        count = data.mask.shape[0]
        if not 0 < self.batch_trajectories < count:
            return data
        chosen = jax.random.choice(key, count, (self.batch_trajectories,), replace=False)
        return jax.tree.map(lambda x: x[chosen], data)

    def fit(
        self, params: Any, opt_state: Any, data: Trajectories, steps: int, key: jax.Array
    ) -> tuple[Any, Any, dict[str, jax.Array]]:
        """`steps` Adam steps on the flow loss, each on a minibatch (Alg. 3's loop)."""

        def step(carry, step_key):
            params, opt_state = carry
            batch_key, loss_key = jax.random.split(step_key)
            loss, grads = jax.value_and_grad(self.flow_loss)(params, self.minibatch(data, batch_key), loss_key)
            updates, opt_state = self.optimizer.update(grads, opt_state)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = jax.lax.scan(step, (params, opt_state), jax.random.split(key, steps))
        return params, opt_state, {"ftg/flow_loss": losses[-1]}

    def pick_action(self, flow_params: Any, key: jax.Array, obs: jax.Array) -> jax.Array:
        """(A,) one of K uniform candidate actions, drawn with probability F(s, a_k) / sum_k F(s, a_k)."""
        candidate_key, pick_key = jax.random.split(key)
        candidates = self.uniform_actions(candidate_key, (self.candidates,))
        logits = self.log_flows_at(flow_params, obs, candidates)
        return candidates[jax.random.categorical(pick_key, logits)]

    def generate(self, flow_params: Any, env, key: jax.Array, count: int) -> Transition:
        """(count, horizon) trajectories of the flow policy rolled in `env` from fresh resets."""
        act = lambda step_key, state: self.pick_action(flow_params, step_key, state.obs)  # noqa: E731
        return rollout_episodes(env, act, key, count, env.horizon)

    def generate_pair(self, expert_flow: Any, nominal_flow: Any, env, key: jax.Array, count: int):
        """`generate` for the expert and the nominal flow in one rollout (the flows vmapped, so both
        groups of episodes step the env together): two (count, horizon) Transitions."""
        flows = jax.tree.map(lambda e, n: jnp.stack([e, n]), expert_flow, nominal_flow)
        made = jax.vmap(lambda flow, k: self.generate(flow, env, k, count))(flows, jax.random.split(key))
        return jax.tree.map(lambda x: x[0], made), jax.tree.map(lambda x: x[1], made)

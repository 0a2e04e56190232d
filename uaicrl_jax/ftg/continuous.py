"""Flow-based trajectory generation in continuous spaces (paper Section 4.2, Eq. 9-10, Alg. 3).

An edge-flow network gives log F(s, a); a retrieval network G(s', a) predicts the parent state s
of s' under action a, fitted by MSE on the data's transitions. For every state s_t of a
trajectory (s_0 .. s_T), with M actions a_m drawn uniformly from the action box,

    inflow(s_t)  = log[eps + sum_m exp log F(G(s_t, a_m), a_m)]
    outflow(s_t) = log[eps + lam R(s_t) + sum_m exp log F(s_t, a_m)],   R = 1 at s_T, else 0 (Eq. 9)

and the flow loss is the mean over the trajectories of sum_t (inflow - outflow)^2 (Eq. 10). G is
held fixed inside the flow loss. Generation rolls the flow policy in the environment from a fresh
reset: at each state, K candidate actions are drawn uniformly and one is picked with probability
proportional to its flow F(s, a_k).

The authors' code departs from this (reference_algorithms.md §5.1): softplus flows summed directly
with the data's own edges added, lam = M + 1, one gradient step per ICRL iteration, and
"generation" that pairs each nominal state with a flow-picked action without stepping the env.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from uaicrl_jax.networks import MLP
from uaicrl_jax.rollout import Transition, rollout_episodes


class Trajectories(NamedTuple):
    """Transitions of N trajectories padded to T steps: obs, next_obs (N, T, D), action (N, T, A),
    mask (N, T). The states the flow is matched on are s_0 = obs[:, 0] and every valid next_obs."""

    obs: jax.Array
    action: jax.Array
    next_obs: jax.Array
    mask: jax.Array


class FlowParams(NamedTuple):
    flow: Any
    retrieval: Any


class FlowOptState(NamedTuple):
    flow: Any
    retrieval: Any


def from_transitions(traj: Transition) -> Trajectories:
    return Trajectories(traj.obs, traj.action, traj.next_obs, traj.valid)


@dataclasses.dataclass(frozen=True)
class ContinuousFTG:
    obs_size: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    hidden: tuple[int, ...] = (256, 256)  # Table B.1: F_xi 256, 256
    retrieval_hidden: tuple[int, ...] = (256, 256, 256)  # authors' G (not in Table B.1)
    learning_rate: float = 3e-4  # Table B.1
    retrieval_learning_rate: float = 3e-5  # authors' G
    eps: float = 1.0  # Eq. 10 (authors: 1)
    reward_scale: float = 51.0  # lambda of Eq. 10 (authors' effective value: M + 1)
    sampled_actions: int = 50  # M, Table B.1 "Sample Flows"
    candidates: int = 1000  # K (Table B.1 says 10,000; the authors' code 1,000)
    batch_trajectories: int = 0  # Alg. 3's minibatch of trajectories per fitting step; 0: all of them

    @property
    def action_size(self) -> int:
        return len(self.action_low)

    def init(self, key: jax.Array) -> tuple[FlowParams, FlowOptState]:
        flow_key, retrieval_key = jax.random.split(key)
        flow = MLP(self.hidden, 1).init(flow_key, jnp.zeros((1, self.obs_size + self.action_size)))
        retrieval = MLP(self.retrieval_hidden, self.obs_size).init(
            retrieval_key, jnp.zeros((1, self.obs_size + self.action_size))
        )
        params = FlowParams(flow, retrieval)
        opt = FlowOptState(self.flow_optimizer.init(flow), self.retrieval_optimizer.init(retrieval))
        return params, opt

    @property
    def flow_optimizer(self) -> optax.GradientTransformation:
        return optax.adam(self.learning_rate)

    @property
    def retrieval_optimizer(self) -> optax.GradientTransformation:
        return optax.adam(self.retrieval_learning_rate)

    def log_flow(self, flow_params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        """(...,) log F(s, a)."""
        return MLP(self.hidden, 1).apply(flow_params, jnp.concatenate([obs, action], -1))[..., 0]

    def parent(self, retrieval_params: Any, next_obs: jax.Array, action: jax.Array) -> jax.Array:
        """(..., D) G(s', a): the predicted state that `action` took to `next_obs`."""
        return MLP(self.retrieval_hidden, self.obs_size).apply(
            retrieval_params, jnp.concatenate([next_obs, action], -1)
        )

    def uniform_actions(self, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        low, high = jnp.asarray(self.action_low), jnp.asarray(self.action_high)
        return jax.random.uniform(key, (*shape, self.action_size), minval=low, maxval=high)

    def states(self, data: Trajectories) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(N, T+1, D) s_0 .. s_T, their (N, T+1) mask and the Eq. 9 reward (1 at each s_T)."""
        states = jnp.concatenate([data.obs[:, :1], data.next_obs], axis=1)
        mask = jnp.concatenate([data.mask[:, :1], data.mask], axis=1)
        lengths = jnp.sum(data.mask, axis=1).astype(jnp.int32)  # s_T sits at index T = length
        reward = jax.nn.one_hot(lengths, states.shape[1]) * (lengths > 0)[:, None]
        return states, mask, reward

    def residuals(self, params: FlowParams, data: Trajectories, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(N, T+1) inflow - outflow of Eq. 10 at every state, and the states' mask."""
        states, mask, reward = self.states(data)
        in_key, out_key = jax.random.split(key)
        shape = (*states.shape[:-1], self.sampled_actions)
        sampled_in, sampled_out = self.uniform_actions(in_key, shape), self.uniform_actions(out_key, shape)
        repeated = jnp.broadcast_to(states[..., None, :], (*shape, self.obs_size))
        parents = jax.lax.stop_gradient(self.parent(params.retrieval, repeated, sampled_in))
        log_eps = jnp.log(self.eps)
        inflow = jnp.logaddexp(log_eps, jax.nn.logsumexp(self.log_flow(params.flow, parents, sampled_in), axis=-1))
        out_terms = jax.nn.logsumexp(self.log_flow(params.flow, repeated, sampled_out), axis=-1)
        outflow = jnp.logaddexp(jnp.log(self.eps + self.reward_scale * reward), out_terms)
        return (inflow - outflow) * mask, mask

    def flow_loss(self, flow_params: Any, retrieval_params: Any, data: Trajectories, key: jax.Array) -> jax.Array:
        """Eq. 10: mean over trajectories of the summed squared residuals."""
        residual, mask = self.residuals(FlowParams(flow_params, retrieval_params), data, key)
        present = jnp.maximum(jnp.sum(jnp.any(mask > 0, axis=1)), 1.0)
        return jnp.sum(residual**2) / present

    def retrieval_loss(self, retrieval_params: Any, data: Trajectories) -> jax.Array:
        """MSE of G(s_{t+1}, a_t) against s_t over the valid steps."""
        error = jnp.sum((self.parent(retrieval_params, data.next_obs, data.action) - data.obs) ** 2, axis=-1)
        return jnp.sum(error * data.mask) / jnp.maximum(jnp.sum(data.mask) * self.obs_size, 1.0)

    def minibatch(self, data: Trajectories, key: jax.Array) -> Trajectories:
        """Alg. 3's minibatch: `batch_trajectories` of the N trajectories, drawn without replacement
        (all N when the setting is 0 or at least N)."""
        count = data.mask.shape[0]
        if not 0 < self.batch_trajectories < count:
            return data
        chosen = jax.random.choice(key, count, (self.batch_trajectories,), replace=False)
        return jax.tree.map(lambda x: x[chosen], data)

    def fit(
        self, params: FlowParams, opt: FlowOptState, data: Trajectories, steps: int, key: jax.Array
    ) -> tuple[FlowParams, FlowOptState, dict[str, jax.Array]]:
        """`steps` Adam steps on G's MSE and on the flow loss, each on a minibatch (Alg. 3's loop)."""

        def step(carry, step_key):
            params, opt = carry
            batch_key, loss_key = jax.random.split(step_key)
            batch = self.minibatch(data, batch_key)
            retrieval_loss, retrieval_grads = jax.value_and_grad(self.retrieval_loss)(params.retrieval, batch)
            updates, retrieval_opt = self.retrieval_optimizer.update(retrieval_grads, opt.retrieval)
            retrieval = optax.apply_updates(params.retrieval, updates)
            flow_loss, flow_grads = jax.value_and_grad(self.flow_loss)(params.flow, retrieval, batch, loss_key)
            updates, flow_opt = self.flow_optimizer.update(flow_grads, opt.flow)
            flow = optax.apply_updates(params.flow, updates)
            return (FlowParams(flow, retrieval), FlowOptState(flow_opt, retrieval_opt)), (flow_loss, retrieval_loss)

        (params, opt), (flow_losses, retrieval_losses) = jax.lax.scan(step, (params, opt), jax.random.split(key, steps))
        return params, opt, {"ftg/flow_loss": flow_losses[-1], "ftg/retrieval_loss": retrieval_losses[-1]}

    def pick_action(self, flow_params: Any, key: jax.Array, obs: jax.Array) -> jax.Array:
        """(A,) one of K uniform candidate actions, drawn with probability F(s, a_k) / sum_k F(s, a_k)."""
        candidate_key, pick_key = jax.random.split(key)
        candidates = self.uniform_actions(candidate_key, (self.candidates,))
        logits = self.log_flow(flow_params, jnp.broadcast_to(obs, (self.candidates, self.obs_size)), candidates)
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

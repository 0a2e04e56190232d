"""Episode rollouts as one `lax.scan`, vmapped over episodes; no host round trip."""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp


class Transition(NamedTuple):
    """One step of a batch of episodes; every field is (E, T, ...) after `rollout_episodes`."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    cost: jax.Array  # the TRUE cost of the step (info["cost"])
    terminated: jax.Array
    truncated: jax.Array
    next_obs: jax.Array
    valid: jax.Array  # 1 for steps taken before the episode ended


ActionFn = Callable[[jax.Array, Any], jax.Array]  # (key, env state) -> action


def rollout_episodes(env, action_fn: ActionFn, key: jax.Array, num_episodes: int, horizon: int) -> Transition:
    """Roll `num_episodes` episodes of at most `horizon` steps from fresh resets."""

    def one_episode(episode_key):
        reset_key, act_key = jax.random.split(episode_key)
        state = env.reset(reset_key)

        def step(state, step_key):
            action = action_fn(step_key, state)
            next_state = env.step(state, action)
            valid = 1.0 - state.done
            transition = Transition(
                obs=state.obs,
                action=action,
                reward=next_state.reward * valid,
                cost=next_state.info["cost"] * valid,
                terminated=(next_state.done - next_state.info["truncation"]) * valid,
                truncated=next_state.info["truncation"] * valid,
                next_obs=next_state.obs,
                valid=valid,
            )
            return next_state, transition

        _, transitions = jax.lax.scan(step, state, jax.random.split(act_key, horizon))
        return transitions

    return jax.vmap(one_episode)(jax.random.split(key, num_episodes))


def tabular_action_fn(env, policy: jax.Array) -> ActionFn:
    """Sample actions from a (S, A) table indexed by the env's cell, or from a (T, S, A) table
    indexed by the step of the episode too (a policy that depends on the steps left)."""

    def act(key, state):
        cell = env.cell_of(state.obs)
        if policy.ndim == 3:  # (T, S, A): entry t acts at step t
            probs = policy[jnp.minimum(state.pipeline_state["t"], policy.shape[0] - 1), cell]
        else:
            probs = policy[cell]
        return jax.random.categorical(key, jnp.log(jnp.maximum(probs, 1e-30))).astype(jnp.int32)

    return act

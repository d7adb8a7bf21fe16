"""Exploration: epsilon schedules and epsilon-greedy action choice (pure jnp)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from qrl.agents.config import DDQNConfig


def linear_epsilon(step: jax.Array, start: float, end: float, duration: int) -> jax.Array:
    """Epsilon going linearly from `start` to `end` over `duration` steps, then held at `end`."""
    frac = jnp.clip(jnp.asarray(step, jnp.float32) / duration, 0.0, 1.0)
    return start + (end - start) * frac


def multiplicative_epsilon(
    episodes: jax.Array, start: float, decay: float, minimum: float
) -> jax.Array:
    """Epsilon `start * decay**episodes`, floored at `minimum` (the paper: 1.0, x0.99, 0.01)."""
    value = start * jnp.power(decay, jnp.asarray(episodes, jnp.float32))
    return jnp.maximum(value, minimum)


def epsilon_from_config(
    config: DDQNConfig, agent_step: jax.Array, episodes: jax.Array
) -> jax.Array:
    """The config's training epsilon after `agent_step` actions and `episodes` finished episodes."""
    if config.epsilon_schedule == "linear":
        return linear_epsilon(
            agent_step, config.epsilon_start, config.epsilon_end, config.epsilon_duration
        )
    return multiplicative_epsilon(
        episodes, config.epsilon_start, config.epsilon_decay, config.epsilon_end
    )


def epsilon_greedy(
    key: jax.Array, q: jax.Array, epsilon: jax.Array, n_valid_actions: int | None = None
) -> jax.Array:
    """Random action with probability epsilon, else argmax q; both among the first n_valid only."""
    num_actions = q.shape[-1]
    n_valid = num_actions if n_valid_actions is None else n_valid_actions
    if isinstance(n_valid, int) and not 1 <= n_valid <= num_actions:
        raise ValueError(f"n_valid_actions={n_valid}; use 1..{num_actions} (q has that many)")
    explore_key, action_key = jax.random.split(key)
    allowed = jnp.arange(num_actions) < n_valid
    greedy = jnp.argmax(jnp.where(allowed, q, -jnp.inf), axis=-1)
    random = jax.random.randint(action_key, (), 0, n_valid)
    explore = jax.random.uniform(explore_key) < epsilon
    return jnp.where(explore, random, greedy).astype(jnp.int32)


def updates_due(step: jax.Array | int, num_envs: int, train_freq: int,
                learning_starts: int) -> jax.Array | int:
    """Updates owed after vector step `step` (1-based; `step * num_envs` transitions stored):
    one per `train_freq` transitions, counted over the whole run, so the replay ratio is
    1 / train_freq for any number of envs (3 envs, train_freq 4: 0, 1, 1, 1, 0, 1, ...);
    none before `learning_starts` transitions are stored."""
    owed = (step * num_envs) // train_freq - ((step - 1) * num_envs) // train_freq
    return owed * (step * num_envs >= learning_starts)  # Python ints or int32 arrays


def max_updates_per_step(num_envs: int, train_freq: int) -> int:
    """The most updates `updates_due` asks for after one vector step."""
    return -(-num_envs // train_freq)

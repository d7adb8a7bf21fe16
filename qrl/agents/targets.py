"""TD targets and losses for one transition (rlax style); `jax.vmap` them over a batch.

Only `terminated` zeroes the bootstrap: a truncated (time-limit) transition still bootstraps,
so these functions take no `truncated` argument.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from qrl.agents.config import CHOICES

LOSS_KINDS = CHOICES["loss"]


def _discount(terminated: jax.Array, gamma: float) -> jax.Array:
    """gamma for a non-terminal transition, 0 for a terminal one."""
    return gamma * (1.0 - jnp.asarray(terminated, jnp.float32))


def double_q_target(
    q_next_online: jax.Array,
    q_next_target: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    gamma: float,
) -> jax.Array:
    """Double DQN: r + gamma (1 - terminated) Q_target(s', argmax_a Q_online(s', a))."""
    best = jnp.argmax(q_next_online, axis=-1)
    return reward + _discount(terminated, gamma) * q_next_target[best]


def dqn_target(
    q_next_target: jax.Array, reward: jax.Array, terminated: jax.Array, gamma: float
) -> jax.Array:
    """Plain DQN (the authors' released code): r + gamma (1 - terminated) max_a Q_target(s', a)."""
    return reward + _discount(terminated, gamma) * jnp.max(q_next_target, axis=-1)


def td_loss(q: jax.Array, action: jax.Array, target: jax.Array, kind: str = "mse") -> jax.Array:
    """Loss of Q(s, a) against a fixed target: "mse" (q - y)^2 or "huber" (delta 1)."""
    if kind not in LOSS_KINDS:
        raise ValueError(f"td_loss kind={kind!r}; use one of {LOSS_KINDS}")
    error = q[action] - jax.lax.stop_gradient(target)
    if kind == "mse":
        return jnp.square(error)
    abs_error = jnp.abs(error)
    return jnp.where(abs_error <= 1.0, 0.5 * jnp.square(error), abs_error - 0.5)

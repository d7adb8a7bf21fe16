"""PPO's rollout buffer: one seed's num_steps x num_envs transitions as a pure dataclass, its
advantages and value targets, and its shuffled minibatches."""

from __future__ import annotations

import jax
from flax import struct

from qrl.agents.ppo.rules import gae


@struct.dataclass
class Rollout:
    """Leaves [T, E, ...]: what the agent saw and did, and what followed.

    `reward` already holds gamma V(last obs) where a step limit cut the episode (when the
    config bootstraps truncations); `done` is 1 where the episode ended with that step."""

    obs: jax.Array        # [T, E, *obs_shape] s_t
    action: jax.Array     # [T, E] int32
    log_prob: jax.Array   # [T, E] log pi_old(a_t|s_t)
    value: jax.Array      # [T, E] V_old(s_t)
    reward: jax.Array     # [T, E]
    done: jax.Array       # [T, E] bool


@struct.dataclass
class Batch:
    """Leaves [B, ...]: flat transitions with their advantages and value targets."""

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    advantage: jax.Array
    target: jax.Array


def advantages(rollout: Rollout, last_value: jax.Array, gamma: float,
               lam: float) -> tuple[jax.Array, jax.Array]:
    """(advantages[T, E], value targets[T, E]): `gae` down each env's column;
    last_value[E] = V(s_T)."""
    adv = jax.vmap(gae, in_axes=(1, 1, 1, 0, None, None), out_axes=1)(
        rollout.reward, rollout.value, rollout.done, last_value, gamma, lam)
    return adv, adv + rollout.value


def flat_batch(rollout: Rollout, last_value: jax.Array, gamma: float, lam: float) -> Batch:
    """The rollout's T x E transitions, flattened, with advantages and targets."""
    adv, target = advantages(rollout, last_value, gamma, lam)
    flat = lambda x: x.reshape((-1, *x.shape[2:]))  # noqa: E731
    return Batch(flat(rollout.obs), flat(rollout.action), flat(rollout.log_prob),
                 flat(rollout.value), flat(adv), flat(target))


def minibatches(batch: Batch, key: jax.Array, n: int) -> Batch:
    """`batch` shuffled by `key` and cut into n minibatches: leaves [n, B / n, ...]."""
    size = batch.action.shape[0]
    order = jax.random.permutation(key, size)
    return jax.tree.map(lambda x: x[order].reshape((n, size // n, *x.shape[1:])), batch)

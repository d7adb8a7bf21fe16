"""Uniform ring replay buffer of whole transitions, for small observations (CartPole, MinAtar).

Pure `init / add / sample` over a `flax.struct` state; jit-able, and vmap-able over a
leading seed axis (each seed its own buffer and key):

    states = jax.vmap(lambda _: init(capacity, example))(jnp.arange(num_seeds))
    states = jax.vmap(add)(states, transitions)          # leaves [S, E, ...]
    batch = jax.vmap(sample, (0, 0, None))(states, keys, 32)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One transition (or a batch, with leading axes): o_t, a_t, r_t, o_{t+1} and the two ends."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array  # the episode ended: no bootstrap
    truncated: jax.Array  # cut by a time limit: still bootstraps


@struct.dataclass
class TransitionBufferState:
    """Ring storage with leading axis `capacity`, the next write slot and the filled count."""

    data: Transition
    pos: jax.Array  # int32: the slot the next transition goes to
    size: jax.Array  # int32: how many slots hold data (<= capacity)


def capacity_of(state: TransitionBufferState) -> int:
    """The buffer's capacity (static: read from the storage shape)."""
    return jax.tree_util.tree_leaves(state.data)[0].shape[0]


def init(capacity: int, example_transition: Transition) -> TransitionBufferState:
    """An empty buffer of `capacity` slots shaped like one (unbatched) example transition."""
    if int(capacity) <= 0:
        raise ValueError(f"capacity={capacity}; it must be a positive int")

    def _zeros(leaf):
        leaf = jnp.asarray(leaf)
        return jnp.zeros((int(capacity),) + leaf.shape, leaf.dtype)

    data = jax.tree_util.tree_map(_zeros, example_transition)
    zero = jnp.zeros((), jnp.int32)
    return TransitionBufferState(data=data, pos=zero, size=zero)


def add(state: TransitionBufferState, transitions: Transition,
        valid: jax.Array | None = None) -> TransitionBufferState:
    """Write E transitions (leaves with a leading axis E >= 1) at once, wrapping around;
    where `valid` [E] is False (an autoreset step) that transition is skipped."""
    capacity = capacity_of(state)
    stored = jax.tree_util.tree_leaves(state.data)
    new = jax.tree_util.tree_leaves(transitions)
    if len(stored) != len(new):
        raise ValueError("add: transitions must have the same fields as the buffer's example")
    num = jnp.shape(new[0])[0] if jnp.ndim(new[0]) else None
    for s, n in zip(stored, new, strict=True):
        if num is None or jnp.shape(n) != (num,) + s.shape[1:]:
            raise ValueError(
                f"add: got a leaf of shape {jnp.shape(n)}, expected (E,) + {s.shape[1:]}; "
                "give transitions a leading axis of E parallel envs (E >= 1)"
            )
    if num > capacity:
        raise ValueError(f"add: {num} transitions at once exceed capacity {capacity}")
    keep = jnp.ones(num, bool) if valid is None else jnp.asarray(valid, bool).reshape(num)
    offset = jnp.cumsum(keep.astype(jnp.int32)) - 1
    idx = jnp.where(keep, (state.pos + offset) % capacity, capacity)  # capacity: dropped
    data = jax.tree_util.tree_map(
        lambda s, n: s.at[idx].set(jnp.asarray(n, s.dtype), mode="drop"), state.data,
        transitions)
    num = jnp.sum(keep, dtype=jnp.int32)
    pos = (state.pos + num) % capacity
    size = jnp.minimum(state.size + num, capacity).astype(jnp.int32)
    return TransitionBufferState(data=data, pos=pos.astype(jnp.int32), size=size)


def can_sample(state: TransitionBufferState, batch_size: int) -> jax.Array:
    """Whether at least `batch_size` transitions are stored (a bool array)."""
    return state.size >= batch_size


def sample(state: TransitionBufferState, key: jax.Array, batch_size: int) -> Transition:
    """`batch_size` transitions drawn uniformly, with replacement, from the filled slots only."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree_util.tree_map(lambda x: x[idx], state.data)

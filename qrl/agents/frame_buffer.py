"""Atari replay buffer storing each 84x84 uint8 frame once; frame stacks are rebuilt at sampling.

Layout: E parallel streams (one per env of the seed), each a ring of `capacity // E` entries.
Entry i of a stream holds the newest frame of observation o_i, the action a_i taken in o_i, the
reward r_i and the terminated/truncated flags that followed, `first` (o_i starts an episode)
and `valid` (o_i -> o_{i+1} is a real transition). The next observation's frame is entry i+1,
so the env must hand back the final observation before resetting (gymnasium's "next-step"
autoreset: the step after a terminal one ignores its action; add it with valid=False).

Sampling entry i gives obs = frames i-S+1..i and next_obs = frames i-S+2..i+1 stacked
channels-last ([B, H, W, S], channel -1 the newest); frames from an earlier episode than the
stack's newest frame are zeros (as DeepMind and Dopamine do). Only valid entries are drawn:
valid_i, i+1 already written, and (once the ring has wrapped) no stack reaching past the
oldest retained entry (before the first wrap, slots not yet written read as zeros).

Memory (see `memory_bytes`): at capacity 1,000,000 frames of 84x84 uint8 that is about
7 GB per seed (7,056 bytes a frame plus 12 bytes of action, reward and flags).

Jit-able and vmap-able over a leading seed axis, as `transition_buffer`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from qrl.agents.transition_buffer import Transition


@struct.dataclass
class FrameBufferState:
    """E rings of frames [E, C, H, W] uint8 and per-step metadata [E, C], written in lockstep."""

    frames: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    first: jax.Array
    valid: jax.Array
    pos: jax.Array  # int32: the slot the next step goes to (same in every stream)
    size: jax.Array  # int32: written entries per stream (<= C)
    stack_size: int = struct.field(pytree_node=False, default=4)


def memory_bytes(capacity: int, num_envs: int = 1, frame_shape: tuple[int, ...] = (84, 84)) -> int:
    """Bytes of storage for `capacity` frames (~7 GB per seed at 1,000,000 frames of 84x84)."""
    per_stream = int(capacity) // int(num_envs)
    per_entry = math.prod(frame_shape) + 4 + 4 + 4  # uint8 frame, int32, float32, 4 bools
    return per_stream * int(num_envs) * per_entry


def init(
    capacity: int,
    num_envs: int = 1,
    frame_shape: tuple[int, ...] = (84, 84),
    stack_size: int = 4,
) -> FrameBufferState:
    """An empty buffer of `capacity // num_envs` entries per stream for `num_envs` streams."""
    if int(num_envs) <= 0 or int(stack_size) <= 0:
        raise ValueError(f"num_envs={num_envs}, stack_size={stack_size}; both must be positive")
    per_stream = int(capacity) // int(num_envs)
    if per_stream < int(stack_size) + 1:
        raise ValueError(
            f"capacity={capacity} gives {per_stream} entries per stream for {num_envs} envs; "
            f"use a capacity of at least {(int(stack_size) + 1) * int(num_envs)}"
        )
    shape = (int(num_envs), per_stream)
    flags = jnp.zeros(shape, bool)
    zero = jnp.zeros((), jnp.int32)
    return FrameBufferState(
        frames=jnp.zeros(shape + tuple(frame_shape), jnp.uint8),
        action=jnp.zeros(shape, jnp.int32),
        reward=jnp.zeros(shape, jnp.float32),
        terminated=flags,
        truncated=flags,
        first=flags,
        valid=flags,
        pos=zero,
        size=zero,
        stack_size=int(stack_size),
    )


def add(
    state: FrameBufferState,
    frame: jax.Array,
    action: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    first: jax.Array,
    valid: jax.Array,
) -> FrameBufferState:
    """Write one env step of every stream: frame [E, H, W] uint8 (o_t's newest), the rest [E]."""
    num_envs, capacity = state.action.shape
    frame_shape = state.frames.shape[2:]
    if jnp.shape(frame) != (num_envs,) + frame_shape:
        raise ValueError(
            f"add: frame has shape {jnp.shape(frame)}, expected {(num_envs,) + frame_shape} "
            "(the newest frame of each env's current observation)"
        )
    if jnp.asarray(frame).dtype != jnp.uint8:
        raise ValueError(f"add: frame dtype is {jnp.asarray(frame).dtype}; pass uint8 pixels")
    named = dict(action=action, reward=reward, terminated=terminated, truncated=truncated,
                 first=first, valid=valid)
    for name, value in named.items():
        if jnp.shape(value) != (num_envs,):
            raise ValueError(f"add: {name} has shape {jnp.shape(value)}, expected ({num_envs},)")
    p = state.pos

    def put(store: jax.Array, value: jax.Array) -> jax.Array:
        return store.at[:, p].set(jnp.asarray(value, store.dtype))

    return state.replace(
        frames=put(state.frames, frame),
        action=put(state.action, action),
        reward=put(state.reward, reward),
        terminated=put(state.terminated, terminated),
        truncated=put(state.truncated, truncated),
        first=put(state.first, first),
        valid=put(state.valid, valid),
        pos=((p + 1) % capacity).astype(jnp.int32),
        size=jnp.minimum(state.size + 1, capacity).astype(jnp.int32),
    )


def _oldest(state: FrameBufferState) -> jax.Array:
    """Slot of the oldest retained entry (0 until the ring wraps, then the write slot)."""
    capacity = state.action.shape[1]
    return (state.pos - state.size) % capacity


def valid_mask(state: FrameBufferState) -> jax.Array:
    """Bool [E, C]: the entries `sample` may draw."""
    capacity = state.action.shape[1]
    age = (jnp.arange(capacity) - _oldest(state)) % capacity  # 0 oldest .. size-1 newest
    not_newest = age < state.size - 1
    no_wrap = (state.size < capacity) | (age >= state.stack_size - 1)
    return state.valid & (not_newest & no_wrap)[None, :]


def num_valid(state: FrameBufferState) -> jax.Array:
    """How many entries can be sampled (int32)."""
    return jnp.sum(valid_mask(state), dtype=jnp.int32)


def can_sample(state: FrameBufferState, batch_size: int) -> jax.Array:
    """Whether at least `batch_size` valid entries are stored (a bool array)."""
    return num_valid(state) >= batch_size


def _keep(start: jax.Array) -> jax.Array:
    """Bool [B, T]: frame w is kept iff no episode start lies after it in the window (w, T-1]."""
    later = jnp.flip(jnp.cumsum(jnp.flip(start[:, 1:], -1), -1), -1) > 0
    return jnp.concatenate([~later, jnp.ones_like(start[:, :1])], axis=-1)


SEARCH_BLOCK = 1024  # entries per block of `_nth_valid`'s two-level search


def _nth_valid(mask: jax.Array, key: jax.Array, batch_size: int) -> jax.Array:
    """[B] flat indices of the r-th True entries of `mask` [N], r uniform in [0, #True)
    (N - 1 where none is True): the flat cumsum + searchsorted over all N entries, done in
    two levels (per-block counts, then one block per draw) so that a draw reads O(N / block
    + block) counts, not a scan over the whole buffer (8 ms at 750k entries on a CPU core)."""
    n, k = mask.shape[0], SEARCH_BLOCK
    full = n // k  # whole blocks; a short last block holds the rest (a pad ran 6x slower)
    per_block = jnp.sum(mask[:full * k].reshape(full, k), axis=1, dtype=jnp.int32)
    if n % k:
        per_block = jnp.concatenate([per_block, jnp.sum(mask[full * k:], dtype=jnp.int32)[None]])
    blocks = per_block.shape[0]
    upto = jnp.cumsum(per_block, dtype=jnp.int32)  # [blocks] True entries up to each end
    r = jax.random.randint(key, (batch_size,), 0, jnp.maximum(upto[-1], 1))
    block = jnp.minimum(jnp.sum(upto[None, :] <= r[:, None], axis=1), blocks - 1)
    idx = block[:, None] * k + jnp.arange(k)  # [B, k] the drawn blocks' entries
    inside = mask[jnp.minimum(idx, n - 1)] & (idx < n)
    within = jnp.cumsum(inside, axis=1, dtype=jnp.int32)
    before = upto[block] - per_block[block]
    j = jnp.sum(within <= (r - before)[:, None], axis=1)
    return jnp.minimum(block * k + j, n - 1).astype(jnp.int32)


def sample(state: FrameBufferState, key: jax.Array, batch_size: int) -> Transition:
    """`batch_size` transitions uniform over valid entries; obs [B, H, W, S] uint8, zero-masked."""
    num_envs, capacity = state.action.shape
    s = state.stack_size
    flat = _nth_valid(valid_mask(state).reshape(-1), key, batch_size)
    env, i = flat // capacity, flat % capacity
    slots = (i[:, None] + jnp.arange(-(s - 1), 2)) % capacity  # [B, S+1]: i-S+1 .. i+1
    rows = env[:, None]
    frames = state.frames[rows, slots]  # [B, S+1, H, W]
    start = state.first[rows, slots]  # valid stacks never reach past the oldest entry
    keep_obs = _keep(start[:, :s])
    keep_next = _keep(start[:, 1:])
    extra = (1,) * (frames.ndim - 2)
    obs = frames[:, :s] * keep_obs.reshape(keep_obs.shape + extra).astype(jnp.uint8)
    nxt = frames[:, 1:] * keep_next.reshape(keep_next.shape + extra).astype(jnp.uint8)
    return Transition(
        obs=jnp.moveaxis(obs, 1, -1),  # [B, S, H, W] -> [B, H, W, S]
        action=state.action[env, i],
        reward=state.reward[env, i],
        next_obs=jnp.moveaxis(nxt, 1, -1),
        terminated=state.terminated[env, i],
        truncated=state.truncated[env, i],
    )

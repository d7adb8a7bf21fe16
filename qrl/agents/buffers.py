"""One replay-buffer interface over both storages (flashbax style): a `Buffer` bundle of
pure `init / add / sample / can_sample` functions, validated and chosen once at
construction, so the training loops never ask which kind they hold.

- `transition`: whole transitions (CartPole, MinAtar), `qrl.agents.transition_buffer`;
- `frames`: each 84x84 Atari frame once, stacks rebuilt at sampling,
  `qrl.agents.frame_buffer`.

`add(state, batch, first, valid)` takes one vector step of E envs: `batch` a `Transition`
with leaves [E, ...] (o_t, a_t, r_t, o_{t+1}, terminated, truncated), `first` [E] (o_t
starts an episode), `valid` [E] (o_t -> o_{t+1} is a real transition, False on an
autoreset step). `sample(state, key) -> Transition` of [batch_size, ...] leaves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import chex
import jax
import jax.numpy as jnp

from qrl.agents import frame_buffer as fbuf
from qrl.agents import transition_buffer as tbuf
from qrl.agents.transition_buffer import Transition
from qrl.errors import ConfigError

BUFFER_KINDS = ("transition", "frames")


@dataclass(frozen=True, eq=False)
class Buffer:
    """Pure replay functions of one storage kind (see the module doc)."""

    kind: str
    init: Callable[[], Any]
    add: Callable[[Any, Transition, jax.Array, jax.Array], Any]
    sample: Callable[[Any, jax.Array], Transition]
    can_sample: Callable[[Any], jax.Array]
    cut: Callable[[Any], Any]  # the stream ends here (a resume that restarts the games)


def buffer_kind(obs_shape: tuple[int, ...], obs_dtype: Any) -> str:
    """`frames` for stacked uint8 screens [H, W, stack], else `transition`."""
    return "frames" if len(obs_shape) == 3 and jnp.dtype(obs_dtype) == jnp.uint8 else "transition"


def make_buffer(capacity: int, batch_size: int, num_envs: int, obs_shape: tuple[int, ...],
                obs_dtype: Any = jnp.float32) -> Buffer:
    """The buffer for these observations, `capacity` transitions (frames) per seed."""
    obs_shape, kind = tuple(obs_shape), buffer_kind(obs_shape, obs_dtype)
    if batch_size < 1 or capacity < batch_size:
        raise ConfigError(f"replay capacity {capacity} must be at least the batch size "
                          f"{batch_size}")
    if num_envs > capacity:
        raise ConfigError(f"replay capacity {capacity} is smaller than --envs {num_envs}")

    def check(batch: Transition, first: jax.Array, valid: jax.Array) -> None:
        chex.assert_tree_shape_prefix(batch, (num_envs,))
        chex.assert_shape([batch.obs, batch.next_obs], (num_envs, *obs_shape))
        chex.assert_shape([batch.action, batch.reward, batch.terminated, batch.truncated,
                           first, valid], (num_envs,))

    def checked(batch: Transition) -> Transition:
        chex.assert_tree_shape_prefix(batch, (batch_size,))
        chex.assert_shape([batch.obs, batch.next_obs], (batch_size, *obs_shape))
        return batch

    if kind == "frames":
        frame_shape, stack = obs_shape[:2], obs_shape[2]

        def init_frames() -> fbuf.FrameBufferState:
            return fbuf.init(capacity, num_envs, frame_shape, stack)

        def add_frames(state, batch, first, valid):
            check(batch, first, valid)
            return fbuf.add(state, batch.obs[..., -1], batch.action, batch.reward,
                            batch.terminated, batch.truncated, first, valid)

        def cut_frames(state):
            newest = (state.pos - 1) % state.valid.shape[1]
            return state.replace(valid=state.valid.at[:, newest].set(False))

        try:
            jax.eval_shape(init_frames)  # validates the capacity per stream, allocates nothing
        except ValueError as err:
            raise ConfigError(str(err)) from None
        return Buffer(kind, init_frames, add_frames,
                      lambda s, k: checked(fbuf.sample(s, k, batch_size)),
                      lambda s: fbuf.can_sample(s, batch_size), cut_frames)

    def init_transitions() -> tbuf.TransitionBufferState:
        z = jnp.zeros(obs_shape, obs_dtype)
        return tbuf.init(capacity, Transition(z, jnp.zeros((), jnp.int32), jnp.zeros(()), z,
                                              jnp.zeros((), bool), jnp.zeros((), bool)))

    def add_transitions(state, batch, first, valid):
        check(batch, first, valid)
        return tbuf.add(state, batch, valid)

    return Buffer(kind, init_transitions, add_transitions,
                  lambda s, k: checked(tbuf.sample(s, k, batch_size)),
                  lambda s: tbuf.can_sample(s, batch_size), lambda s: s)

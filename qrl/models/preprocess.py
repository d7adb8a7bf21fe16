"""Observation preprocessing shared by every model: pixel scaling and frame-shape checks."""

from collections.abc import Sequence

import jax
import jax.numpy as jnp

SMALL_FRAME = 36  # frames with a side below this (MinAtar's 10x10) get the small-frame layers


def scale_frames(x: jax.Array) -> jax.Array:
    """Map uint8 frames to float32 in [0, 1] (x / 255); bool -> 0/1 float32; floats unchanged."""
    x = jnp.asarray(x)
    if x.dtype == jnp.uint8:
        return x.astype(jnp.float32) / 255.0
    if x.dtype == jnp.bool_:
        return x.astype(jnp.float32)
    if jnp.issubdtype(x.dtype, jnp.floating):
        return x
    raise ValueError(
        f"scale_frames expects uint8, bool or float frames, got {x.dtype}; cast the observation"
    )


def frame_shape(obs_shape: Sequence[int]) -> tuple[int, int, int]:
    """Validate a channels-last (H, W, C) observation shape and return it as a tuple."""
    shape = tuple(int(s) for s in obs_shape)
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"expected a frame observation shape (H, W, C), got {shape}")
    h, w, c = shape
    if h < min(w, c):
        raise ValueError(f"observation shape {shape} looks channels-first; transpose to (H, W, C)")
    return shape


def is_small_frame(obs_shape: Sequence[int]) -> bool:
    """True for frames too small for the Atari layers (a side below SMALL_FRAME, e.g. MinAtar)."""
    h, w, _ = frame_shape(obs_shape)
    return min(h, w) < SMALL_FRAME

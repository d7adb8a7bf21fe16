"""Kernel initializers that compile fast on XLA CPU.

`jax.random` draws over a 4-D shape (a conv kernel) take XLA CPU ~4-5 s each to compile,
against ~0.4-0.6 s for the same number of values drawn flat (this project's 2-core CPU, jax
0.10): a Nature-CNN init compiled in 12.6 s, 3.5 s drawn flat (measured by
benchmarks/init_compile.py, since removed; git keeps it).
Threefry numbers its values in row-major order, so a flat draw reshaped is the same array,
bit for bit; only the compile changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp

Init = Callable[..., jax.Array]


def glorot_uniform() -> Init:
    """Flax's `glorot_uniform` (fan-average variance scaling, uniform), drawn flat.

    Kernels of shape (..., in, out): receptive field = prod(shape[:-2]), fan_in = in * field,
    fan_out = out * field, values uniform in +-sqrt(6 / (fan_in + fan_out)). Returns the
    same values as `flax.linen.initializers.glorot_uniform()` for every shape.
    """
    keras = nn.initializers.glorot_uniform()

    def init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
        shape = tuple(int(d) for d in shape)
        if len(shape) <= 2:
            return keras(key, shape, dtype)
        field = math.prod(shape[:-2])
        fan_in, fan_out = shape[-2] * field, shape[-1] * field
        variance = jnp.array(1.0 / ((fan_in + fan_out) / 2), dtype=dtype)
        flat = jax.random.uniform(key, (math.prod(shape),), dtype, -1)
        return flat.reshape(shape) * jnp.sqrt(3 * variance)

    return init

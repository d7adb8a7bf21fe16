"""`PatchConv`: a VALID, strided 2-D convolution as one matrix product over image patches.

The same parameters as `flax.linen.Conv` (kernel [k, k, C, F], bias [F], the same
initialisation under the same name) and the same function up to float rounding, but
computed as k*k strided slices stacked into patches [..., H', W', k*k*C] and one dot with
the kernel. Why: when a training vmaps several seeds' networks, a convolution's gradient
becomes a grouped convolution (`feature_group_count` = seeds), which XLA:CPU runs on a slow
path: in a 3-seed MinAtar C5Q update the encoder's three gradient convolutions took ~20 of
28.5 ms (2-core x86-64 box, 2026-12-21). Under vmap the patches' dot is a batched matrix
product instead.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

CONV_IMPLS = ("auto", "xla", "patches")


def resolve_conv(conv: str, backend: str) -> str:
    """The conv layers' implementation that runs: "auto" is "patches" on the CPU (MinAtar
    C5Q, 2-core CPU: host engine + patches 99-140 s vs host + xla 333 s; C5Q step 8.9 ms,
    classical 7.7 ms; whole runs 3.2x / 3.0x faster: README Performance) and "xla" elsewhere
    (unmeasured there: XLA's own convolution kept)."""
    if conv == "auto":
        return "patches" if backend == "cpu" else "xla"
    return conv


class PatchConv(nn.Module):
    """Conv(features, kernel x kernel, stride, VALID) on (..., H, W, C) as patches @ kernel."""

    features: int
    kernel: int
    stride: int
    kernel_init: nn.initializers.Initializer = nn.initializers.lecun_normal()

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        k, s = self.kernel, self.stride
        c = x.shape[-1]
        w = self.param("kernel", self.kernel_init, (k, k, c, self.features))
        b = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        h_out = (x.shape[-3] - k) // s + 1
        w_out = (x.shape[-2] - k) // s + 1
        rows = [x[..., i:i + s * (h_out - 1) + 1:s, j:j + s * (w_out - 1) + 1:s, :]
                for i in range(k) for j in range(k)]
        patches = jnp.stack(rows, axis=-2).reshape(*x.shape[:-3], h_out, w_out, k * k * c)
        return patches @ w.reshape(k * k * c, self.features).astype(patches.dtype) + b

"""The re-uploading hybrid's encoder (model.md §8): the environment's trunk, then Dense(n L) with a
last activation (linear | tanh | relu) giving the encoding angles x[l, i] (output l*n + i).

- vector (CartPole):  Dense(16, relu), Dense(16, relu), Dense(n L)
- conv, small frames (MinAtar):  Conv(16, 3x3, stride 1), Conv(16, 4x4, stride 2), Flatten,
  Dense(n L) (the paper's small-frame conv trunk)
- conv, Atari:  the Nature DQN trunk Conv(32, 8x8, stride 4), Conv(64, 4x4, stride 2),
  Conv(64, 3x3, stride 1), Flatten, Dense(n L)
- dense (frames):  the paper's dense trunk (encoders.py), Dense(n L)
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax

from qrl.models.encoders import ConvEncoder, VectorEncoder, make_encoder
from qrl.models.preprocess import frame_shape, is_small_frame

ENCODER_ACTIVATIONS = ("linear", "tanh", "relu")
NATURE_TRUNK = ((32, 8, 4), (64, 4, 2), (64, 3, 1))
SMALL_TRUNK = ((16, 3, 1), (16, 4, 2))


class ActivatedEncoder(nn.Module):
    """`trunk`'s outputs through a last activation (linear: unchanged)."""

    trunk: nn.Module
    activation: str = "linear"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        y = self.trunk(x)
        if self.activation == "tanh":
            return nn.tanh(y)
        if self.activation == "relu":
            return nn.relu(y)
        return y

    def describe(self) -> str:
        text = self.trunk.describe()
        return text if self.activation == "linear" else f"{text}, {self.activation}"


def make_reupload_encoder(kind: str, obs_shape: Sequence[int], n_outputs: int,
                          activation: str = "linear", conv: str = "xla") -> nn.Module:
    """The encoder of `kind` ("vector" | "conv" | "dense") for the re-uploading hybrid."""
    if activation not in ENCODER_ACTIVATIONS:
        raise ValueError(f"unknown encoder activation {activation!r}; valid: "
                         f"{', '.join(ENCODER_ACTIVATIONS)}")
    shape = tuple(int(s) for s in obs_shape)
    if kind == "vector":
        trunk: nn.Module = VectorEncoder(n_outputs, hidden=(16, 16))
    elif kind == "conv":
        if len(shape) != 3:
            raise ValueError(f"a conv encoder needs frames (H, W, C), got shape {shape}")
        small = is_small_frame(frame_shape(shape))
        trunk = ConvEncoder(n_outputs, convs=SMALL_TRUNK if small else NATURE_TRUNK,
                            hidden=(), conv=conv)
    elif kind == "dense":
        trunk = make_encoder(kind, "paper", shape, n_outputs, conv)
    else:
        raise ValueError(f"unknown encoder kind {kind!r}; valid: vector, conv, dense")
    return ActivatedEncoder(trunk, activation)

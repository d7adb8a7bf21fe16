"""Classical encoders mapping observations to the hybrid circuit's encoding angles.

Every encoder ends in a linear Dense(n_outputs) (no squashing); hidden layers use relu; convs
use VALID padding; pixel encoders scale uint8 frames to [0, 1] first; kernels are initialised
glorot-uniform and biases zero (the Keras defaults the authors' code used). Layers chosen by
`make_encoder(kind, arch, obs_shape, n)` (n = n_outputs; "small" = frames with a side < 36,
e.g. MinAtar's 10x10xC; otherwise Atari's 84x84x4):

- dense / paper:    AvgPool(4x4, stride 4), Flatten, Dense(8, relu), Dense(n)
- dense / paper, small:  Flatten, Dense(16, relu), Dense(n)
- dense / released (any frame):  Flatten, Dense(3, relu), Dense(50, relu), Dense(n)
- conv / paper:     Conv(8, 8x8, stride 4), Conv(16, 4x4, stride 2), Conv(16, 3x3, stride 2),
                    Flatten, Dense(32, relu), Dense(n)
- conv / paper, small:   Conv(16, 3x3, stride 1), Conv(16, 4x4, stride 2), Flatten,
                         Dense(32, relu), Dense(n)
- conv / released:  Conv(32, 8x8, stride 6), Conv(64, 4x4, stride 4), Conv(64, 3x3, stride 2),
                    Flatten, Dense(n)
- conv / released, small:  Conv(32, 3x3, stride 1), Conv(64, 4x4, stride 2),
                           Conv(64, 3x3, stride 1), Flatten, Dense(n)

The small-frame stacks see every pixel (`uncovered_rows` is 0 for a 10x10 frame); a 3x3
stride-2 second conv would drop the bottom row, where MinAtar's paddle is. The released
Atari stack leaves the last 10 rows and columns of an 84x84 frame unseen, as the authors'
code does.
- vector / paper:   Dense(16, relu), Dense(16, relu), Dense(n)
- vector / released:  Dense(3, relu), Dense(50, relu), Dense(n) (the released dense
                      encoder's layers on a flat observation)
"""

from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from qrl.models.initializers import glorot_uniform
from qrl.models.patch_conv import PatchConv
from qrl.models.preprocess import frame_shape, is_small_frame, scale_frames

ConvSpec = tuple[int, int, int]  # (features, kernel, stride); square kernel and stride
Init = Callable[..., Any]

KINDS = ("dense", "conv", "vector")
ARCHS = ("paper", "released")

_DEFAULT_INIT = glorot_uniform()  # Keras's default, drawn flat (compiles faster)


def conv_out_size(size: int, kernel: int, stride: int) -> int:
    """Spatial output size of a VALID convolution or pooling (0 if the input is too small)."""
    return max(0, (size - kernel) // stride + 1)


def uncovered_rows(size: int, convs: Sequence[ConvSpec]) -> int:
    """Rows (or columns) at the far edge of a `size`-wide frame a VALID conv stack never reads."""
    out = size
    for _, kernel, stride in convs:
        out = conv_out_size(out, kernel, stride)
    if out == 0:
        return size
    last = out - 1
    for _, kernel, stride in reversed(tuple(convs)):
        last = last * stride + kernel - 1
    return size - 1 - last


def min_frame_side(convs: Sequence[ConvSpec]) -> int:
    """Smallest frame side for which a VALID conv stack still gives a 1x1 output."""
    side = 1
    for _, kernel, stride in reversed(tuple(convs)):
        side = kernel + (side - 1) * stride
    return side


def _dense_layers(hidden: Sequence[int], n_outputs: int, init: Init, x: jax.Array) -> jax.Array:
    """Apply Dense(h, relu) for each h in hidden, then a linear Dense(n_outputs)."""
    for h in hidden:
        x = nn.relu(nn.Dense(h, kernel_init=init)(x))
    return nn.Dense(n_outputs, kernel_init=init)(x)


def _check_frames(x: jax.Array, name: str) -> None:
    """Raise a one-line ValueError unless x is a batch of (H, W, C) frames."""
    if x.ndim < 3:
        raise ValueError(f"{name} expects frames shaped (..., H, W, C), got shape {x.shape}")


def _dense_text(hidden: Sequence[int], n_outputs: int) -> list[str]:
    """Layer names of a Dense stack, for describe()."""
    return [f"Dense({h}, relu)" for h in hidden] + [f"Dense({n_outputs})"]


class VectorEncoder(nn.Module):
    """MLP on flat observations (..., d): Dense(h, relu) per hidden size, then Dense(n_outputs)."""

    n_outputs: int
    hidden: tuple[int, ...] = (16, 16)
    kernel_init: Init = _DEFAULT_INIT

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Map observations (..., d) to outputs (..., n_outputs)."""
        x = jnp.asarray(x)
        if x.ndim < 1:
            raise ValueError("VectorEncoder expects observations shaped (..., d), got a scalar")
        x = x.astype(jnp.float32)
        return _dense_layers(self.hidden, self.n_outputs, self.kernel_init, x)

    def describe(self) -> str:
        """The layers as text, e.g. 'Dense(16, relu), Dense(16, relu), Dense(72)'."""
        return ", ".join(_dense_text(self.hidden, self.n_outputs))


class DenseEncoder(nn.Module):
    """Frame MLP: scale, AvgPool(pool x pool) if pool > 1, Flatten, Dense(h, relu)..., Dense(n)."""

    n_outputs: int
    hidden: tuple[int, ...] = (8,)
    pool: int = 4
    kernel_init: Init = _DEFAULT_INIT

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Map frames (..., H, W, C) (uint8 or float) to outputs (..., n_outputs)."""
        x = scale_frames(x)
        _check_frames(x, "DenseEncoder")
        if self.pool > 1:
            h, w = x.shape[-3], x.shape[-2]
            if min(h, w) < self.pool:
                raise ValueError(f"DenseEncoder pool {self.pool} is larger than the {h}x{w} frame")
            window = (self.pool, self.pool)
            x = nn.avg_pool(x, window, strides=window, padding="VALID")
        x = x.reshape(x.shape[:-3] + (-1,))
        return _dense_layers(self.hidden, self.n_outputs, self.kernel_init, x)

    def describe(self) -> str:
        """The layers as text, e.g. 'AvgPool(4x4, stride 4), Flatten, Dense(8, relu), Dense(72)'."""
        head = [f"AvgPool({self.pool}x{self.pool}, stride {self.pool})"] if self.pool > 1 else []
        return ", ".join([*head, "Flatten", *_dense_text(self.hidden, self.n_outputs)])


class ConvEncoder(nn.Module):
    """Frame CNN: Conv(f, k, stride s, VALID, relu)..., Flatten, Dense(h, relu)..., Dense(n)."""

    n_outputs: int
    convs: tuple[ConvSpec, ...] = ((32, 8, 6), (64, 4, 4), (64, 3, 2))
    hidden: tuple[int, ...] = ()
    kernel_init: Init = _DEFAULT_INIT
    conv: str = "xla"  # "xla" (nn.Conv) or "patches" (PatchConv: the same layer as a dot)

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Map frames (..., H, W, C) (uint8 or float) to outputs (..., n_outputs)."""
        x = scale_frames(x)
        _check_frames(x, "ConvEncoder")
        need = min_frame_side(self.convs)
        if min(x.shape[-3], x.shape[-2]) < need:
            raise ValueError(
                f"ConvEncoder convs {self.convs} need frames of at least {need}x{need}, "
                f"got {x.shape[-3]}x{x.shape[-2]}; use the small-frame layers"
            )
        for i, (features, kernel, stride) in enumerate(self.convs):
            if self.conv == "patches":
                conv = PatchConv(features, kernel, stride, self.kernel_init, name=f"Conv_{i}")
            else:
                conv = nn.Conv(features, (kernel, kernel), strides=(stride, stride),
                               padding="VALID", kernel_init=self.kernel_init, name=f"Conv_{i}")
            x = nn.relu(conv(x))
        x = x.reshape(x.shape[:-3] + (-1,))
        return _dense_layers(self.hidden, self.n_outputs, self.kernel_init, x)

    def describe(self) -> str:
        """The layers as text, e.g. 'Conv(32, 8x8, stride 6), ..., Flatten, Dense(48)'."""
        convs = [f"Conv({f}, {k}x{k}, stride {s})" for f, k, s in self.convs]
        return ", ".join([*convs, "Flatten", *_dense_text(self.hidden, self.n_outputs)])


def _recipe(kind: str, arch: str, small: bool) -> tuple[type[nn.Module], dict[str, Any]]:
    """Module class and layer fields for one (kind, arch, frame size) combination."""
    if kind == "vector":
        hidden = (16, 16) if arch == "paper" else (3, 50)
        return VectorEncoder, {"hidden": hidden}
    if kind == "dense":
        if arch == "released":
            return DenseEncoder, {"hidden": (3, 50), "pool": 1}
        return DenseEncoder, {"hidden": (16,), "pool": 1} if small else {"hidden": (8,), "pool": 4}
    if arch == "released":
        if small:
            return ConvEncoder, {"convs": ((32, 3, 1), (64, 4, 2), (64, 3, 1)), "hidden": ()}
        return ConvEncoder, {"convs": ((32, 8, 6), (64, 4, 4), (64, 3, 2)), "hidden": ()}
    if small:
        return ConvEncoder, {"convs": ((16, 3, 1), (16, 4, 2)), "hidden": (32,)}
    return ConvEncoder, {"convs": ((8, 8, 4), (16, 4, 2), (16, 3, 2)), "hidden": (32,)}


def make_encoder(kind: str, arch: str, obs_shape: Sequence[int], n_outputs: int,
                 conv: str = "xla") -> nn.Module:
    """Build the encoder of `kind` ("dense"|"conv"|"vector") and `arch` ("paper"|"released");
    `conv` picks a conv encoder's layer implementation (patch_conv.CONV_IMPLS)."""
    if kind not in KINDS:
        raise ValueError(f"unknown encoder kind {kind!r}; choose one of {', '.join(KINDS)}")
    if arch not in ARCHS:
        raise ValueError(f"unknown encoder arch {arch!r}; choose one of {', '.join(ARCHS)}")
    if isinstance(n_outputs, bool) or not isinstance(n_outputs, int) or n_outputs < 1:
        raise ValueError(f"n_outputs must be a positive int, got {n_outputs!r}")
    shape = tuple(int(s) for s in obs_shape)
    if kind == "vector":
        if len(shape) != 1:
            raise ValueError(f"kind 'vector' needs a flat observation shape (d,), got {shape}")
        small = False
    else:
        if len(shape) != 3:
            raise ValueError(
                f"kind {kind!r} needs a frame observation shape (H, W, C), got {shape}; "
                "use kind='vector' for flat observations"
            )
        small = is_small_frame(frame_shape(shape))
    cls, fields = _recipe(kind, arch, small)
    if cls is ConvEncoder and min(shape[:2]) < min_frame_side(fields["convs"]):
        need = min_frame_side(fields["convs"])
        raise ValueError(
            f"the {arch} conv encoder needs frames of at least {need}x{need}, got {shape}"
        )
    if cls is ConvEncoder:
        fields = {**fields, "conv": conv}
    return cls(n_outputs=n_outputs, **fields)

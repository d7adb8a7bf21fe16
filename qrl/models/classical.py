"""Classical baseline Q-networks: module(obs[B, ...]) -> q[B, A].

They reuse the encoder modules with n_outputs = A (relu hidden layers, VALID convs, uint8
frames scaled to [0, 1], linear output). Built by `make_classical(name, obs_shape, A)`:

- classical (the paper's network, ~4e6 parameters): Conv(32, 8x8, stride 4),
  Conv(64, 4x4, stride 2), Conv(128, 3x3, stride 1), Conv(128, 3x3, stride 1), Flatten,
  Dense(1024, relu), Dense(512, relu), Dense(A)
- nature (Mnih et al. 2015, ~1.7e6): Conv(32, 8x8, stride 4), Conv(64, 4x4, stride 2),
  Conv(64, 3x3, stride 1), Flatten, Dense(512, relu), Dense(A)
- classical-small (the paper's O(10^4) MLP, ~1.4e4): AvgPool(4x4, stride 4), Flatten,
  Dense(8, relu), Dense(32, relu), Dense(A) (no pooling on small frames)
- mlp (flat observations, e.g. CartPole): Dense(64, relu), Dense(64, relu), Dense(A)
- mlp-small (flat observations, the hybrids' size): the hybrids' vector trunk Dense(16, relu),
  Dense(16, relu), then Dense(A) Q-values where the hybrid has the circuit's angles (386
  parameters on CartPole; the hybrids there have 774-1,675)
- minatar (Young & Tian 2019's MinAtar DQN): Conv(16, 3x3, stride 1), Flatten,
  Dense(128, relu), Dense(A)
- minatar-small (~1e4 on 10x10 frames, the hybrids' encoder size): the hybrids' small-frame
  conv encoder, Conv(16, 3x3, 1), Conv(16, 4x4, 2), Flatten, Dense(32, relu), with Dense(A)
  Q-values where the hybrid has the circuit's angles
"""

import math
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax

from qrl.models.encoders import ConvEncoder, DenseEncoder, VectorEncoder, min_frame_side
from qrl.models.preprocess import frame_shape, is_small_frame

NETWORKS = ("classical", "nature", "classical-small", "mlp", "mlp-small", "minatar",
            "minatar-small")
VECTOR_NETWORKS = {"mlp": (64, 64), "mlp-small": (16, 16)}  # hidden sizes

_CONVS = {
    "classical": (((32, 8, 4), (64, 4, 2), (128, 3, 1), (128, 3, 1)), (1024, 512)),
    "nature": (((32, 8, 4), (64, 4, 2), (64, 3, 1)), (512,)),
    "minatar": (((16, 3, 1),), (128,)),
    "minatar-small": (((16, 3, 1), (16, 4, 2)), (32,)),
}


def param_count(params: Any) -> int:
    """Total number of scalars in a parameter pytree (arrays or jax.eval_shape structs)."""
    return sum(math.prod(leaf.shape) for leaf in jax.tree_util.tree_leaves(params))


def make_classical(name: str, obs_shape: Sequence[int], n_actions: int,
                   conv: str = "xla") -> nn.Module:
    """Build the classical Q-network `name` (one of NETWORKS) for obs_shape and n_actions;
    `conv` picks the conv layers' implementation (patch_conv.CONV_IMPLS)."""
    if name not in NETWORKS:
        raise ValueError(f"unknown classical network {name!r}; choose one of {', '.join(NETWORKS)}")
    if isinstance(n_actions, bool) or not isinstance(n_actions, int) or n_actions < 1:
        raise ValueError(f"n_actions must be a positive int, got {n_actions!r}")
    shape = tuple(int(s) for s in obs_shape)
    if name in VECTOR_NETWORKS:
        if len(shape) != 1:
            raise ValueError(f"network {name!r} needs a flat observation shape (d,), got {shape}")
        return VectorEncoder(n_outputs=n_actions, hidden=VECTOR_NETWORKS[name])
    if len(shape) != 3:
        raise ValueError(f"network {name!r} needs frames (H, W, C), got {shape}; use 'mlp'")
    frame_shape(shape)
    if name == "classical-small":
        pool = 1 if is_small_frame(shape) else 4
        return DenseEncoder(n_outputs=n_actions, hidden=(8, 32), pool=pool)
    convs, hidden = _CONVS[name]
    need = min_frame_side(convs)
    if min(shape[:2]) < need:
        raise ValueError(
            f"network {name!r} needs frames of at least {need}x{need}, got {shape}; "
            "use 'minatar' or 'minatar-small' for small frames"
        )
    return ConvEncoder(n_outputs=n_actions, convs=convs, hidden=hidden, conv=conv)

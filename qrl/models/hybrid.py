"""The hybrid Q-network: encoder -> compiled circuit -> readouts -> Q-values."""

from __future__ import annotations

from collections.abc import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from qrl.quantum.circuit import Circuit


def circuit_weight_init(circuit: Circuit, identity: bool = False) -> Callable:
    """uniform(0, 2pi) weights (the released code); identity blocks tie and zero some."""
    ties = np.asarray(circuit.ties, dtype=np.int32).reshape(-1, 2)
    zeros = np.asarray(circuit.zero_weights, dtype=np.int32)

    def init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
        w = jax.random.uniform(key, shape, dtype, 0.0, 2 * jnp.pi)
        if identity:
            w = w.at[ties[:, 0]].set(w[ties[:, 1]]).at[zeros].set(0.0)
        return w

    return init


class HybridQNetwork(nn.Module):
    """obs[B, ...] -> Q[B, A]: the encoder's outputs are the circuit's encoding angles."""

    encoder: nn.Module
    circuit: Circuit
    circuit_fn: Callable  # compile_circuit(circuit, ...)
    n_actions: int
    obs_ndim: int = 3  # dimensions of one observation: 3 for frames, 1 for vectors
    output: str = "Q"
    identity_init: bool = False
    output_scaling: bool = False
    shots: bool = False  # circuit_fn takes a key (quantum/gradients/shots.py): "shots" rng

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        lead = obs.shape[:obs.ndim - self.obs_ndim]
        angles = self.encoder(obs).reshape(-1, self.circuit.n_inputs)
        weights = self.param("circuit_weights",
                             circuit_weight_init(self.circuit, self.identity_init),
                             (self.circuit.n_weights,))
        if self.shots:
            z = self.circuit_fn(angles, weights, self.make_rng("shots"))
        else:
            z = self.circuit_fn(angles, weights)
        if self.output == "D":
            q = nn.Dense(self.n_actions, name="head")(z)
        else:
            q = z
            if self.output_scaling:
                q = q * self.param("output_scale", nn.initializers.ones, (q.shape[-1],))
        return q.reshape(*lead, q.shape[-1])

"""The plan every engine reads: each layer's fused ops, parameter slots and scales, the
readouts' signs, and the angles of a layer from the inputs and weights."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from qrl.quantum.circuit import Circuit
from qrl.quantum.circuit.fusion import FusedLayer, fuse_layer


@dataclass(frozen=True, eq=False)
class LayerPlan:
    """A layer ready to simulate: its fused ops, parameter slots and scales."""

    fused: FusedLayer
    slots: np.ndarray   # [repeats, n_parametric]
    scales: np.ndarray  # [n_parametric]
    gate_names: tuple[str, ...]  # of the parametric gates

    def reads_inputs(self, n_inputs: int) -> bool:
        """Whether any angle comes from the per-sample inputs (slots below n_inputs)."""
        return bool((self.slots < n_inputs).any())


@dataclass(frozen=True, eq=False)
class Plan:
    """A circuit ready to simulate (a 1-qubit circuit gets an idle second qubit)."""

    n_qubits: int
    layers: tuple[LayerPlan, ...]
    signs: np.ndarray  # [2**n, n_readouts] eigenvalues of each Z-string readout


def readout_signs(n_qubits: int, readouts: tuple[tuple[int, ...], ...]) -> np.ndarray:
    """The +-1 diagonal of each Z-string; qubit 0 is the most significant bit."""
    index = np.arange(2**n_qubits)
    cols = []
    for qubits in readouts:
        parity = np.zeros_like(index)
        for q in qubits:
            parity ^= (index >> (n_qubits - 1 - q)) & 1
        cols.append(1 - 2 * parity)
    return np.stack(cols, axis=1).astype(np.float32)


def make_plan(circuit: Circuit, fuse_gates: bool = True) -> Plan:
    """Fuse each layer's gates and gather its parameter slots."""
    n = max(circuit.n_qubits, 2)
    layers = tuple(
        LayerPlan(fuse_layer(layer.gates, n, fuse_gates), layer.slot_array(),
                  layer.scale_array(), tuple(g.name for g in layer.parametric))
        for layer in circuit.layers
    )
    return Plan(n, layers, readout_signs(n, circuit.readouts))


def layer_angles(plan: Plan, params: jnp.ndarray) -> tuple[jnp.ndarray, ...]:
    """Each layer's gate angles [repeats, n_parametric] from the parameter vector."""
    return tuple(params[lp.slots] * lp.scales.astype(params.dtype) for lp in plan.layers)


def layer_angle(lp: LayerPlan, n_inputs: int, inputs: jnp.ndarray | None,
                weights: jnp.ndarray) -> jnp.ndarray:
    """One layer's angles [repeats, n_parametric], reading `inputs` only if its slots do."""
    if not lp.reads_inputs(n_inputs):
        a = weights[lp.slots - n_inputs]
    elif (lp.slots < n_inputs).all():
        a = inputs[lp.slots]
    else:
        a = jnp.concatenate([inputs, weights])[lp.slots]
    return a * lp.scales.astype(a.dtype)


def split_layer_angles(layers: tuple[LayerPlan, ...], n_inputs: int, inputs: jnp.ndarray,
                       weights: jnp.ndarray) -> tuple[jnp.ndarray, ...]:
    """Each layer's angles from one sample's inputs and the weights.

    Under `vmap` over inputs, the weight-only layers' angles (and so their matrices) then
    stay unbatched: built once per batch and applied as one shared matrix.
    """
    return tuple(layer_angle(lp, n_inputs, inputs, weights) for lp in layers)


def scan_repeats(step, carry, xs: jnp.ndarray, reverse: bool = False):
    """`lax.scan` over a layer's repeats, or a plain call when there is one."""
    if xs.shape[0] == 1:
        carry, y = step(carry, xs[0])
        return carry, jax.tree.map(lambda v: v[None], y)
    return jax.lax.scan(step, carry, xs, reverse=reverse)

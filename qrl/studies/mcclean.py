"""McClean et al. (2018) random circuits with a static structure, so one compile serves all draws.

The random circuit is RY(pi/4) on every qubit, then `depth` layers of one random RX/RY/RZ per
qubit (random angle) followed by a CZ ladder, read out as <Z_0>.  Here every layer applies
rx, ry and rz to every qubit with angles `theta * onehot(axis)` (two of them are the identity),
so the random axis and angle are ordinary per-sample circuit inputs; the derivative with respect
to `theta` is the onehot-weighted sum of the three gate-angle derivatives.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from qrl.quantum.circuit import Block, Circuit, Gate, LayerStack

INIT_ANGLE = np.pi / 4
AXES = ("rx", "ry", "rz")


def check_mcclean(n_qubits: int, depth: int) -> None:
    """One-line ValueErrors for impossible sizes."""
    if n_qubits < 1:
        raise ValueError(f"a McClean circuit needs at least 1 qubit, got {n_qubits}")
    if depth < 1:
        raise ValueError(f"a McClean circuit needs depth >= 1, got {depth}")


def mcclean_layer(n_qubits: int) -> Block:
    """rx, ry, rz on every qubit (angles [3q:3q+3]), then CZ(q, q+1) for q = 0..n-2."""
    gates = [Gate(name, (q,), 3 * q + k) for q in range(n_qubits) for k, name in enumerate(AXES)]
    gates += [Gate("cz", (q, q + 1)) for q in range(n_qubits - 1)]
    return Block("mcclean", tuple(gates), 3 * n_qubits)


def mcclean_circuit(n_qubits: int, depth: int) -> Circuit:
    """The static McClean circuit; every parameter is an input: n init angles, then 3n per layer."""
    check_mcclean(n_qubits, depth)
    stack = LayerStack(n_qubits)
    init = Block("ry_init", tuple(Gate("ry", (q,), q) for q in range(n_qubits)), n_qubits)
    stack.add("init", [(init, "input")])
    stack.add("layers", [(mcclean_layer(n_qubits), "input")], repeats=depth)
    return stack.build(((0,),), f"mcclean-{n_qubits}q-d{depth}")


def mcclean_params(axes: jnp.ndarray, angles: jnp.ndarray) -> jnp.ndarray:
    """Circuit inputs [..., n + 3 n depth] from random axes and angles [..., depth, n]."""
    onehot = jax.nn.one_hot(axes, 3, dtype=angles.dtype)  # [..., depth, n, 3]
    rot = (angles[..., None] * onehot).reshape(*angles.shape[:-2], -1)
    init = jnp.full((*angles.shape[:-2], angles.shape[-1]), INIT_ANGLE, angles.dtype)
    return jnp.concatenate([init, rot], axis=-1)


def sample_mcclean(key: jax.Array, n_samples: int, n_qubits: int,
                   depth: int) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Random axes (0, 1, 2 = X, Y, Z) and angles uniform(0, 2pi), each [samples, depth, n]."""
    k_axis, k_angle = jax.random.split(key)
    shape = (n_samples, depth, n_qubits)
    axes = jax.random.randint(k_axis, shape, 0, 3)
    angles = jax.random.uniform(k_angle, shape, jnp.float32, 0.0, 2 * jnp.pi)
    return axes, angles


def theta_gradients(param_grads: jnp.ndarray, axes: jnp.ndarray) -> jnp.ndarray:
    """d/d(theta) [..., depth, n] from d/d(circuit inputs) [..., n + 3 n depth]."""
    depth, n = axes.shape[-2:]
    rot = param_grads[..., n:].reshape(*param_grads.shape[:-1], depth, n, 3)
    return jnp.sum(rot * jax.nn.one_hot(axes, 3, dtype=rot.dtype), axis=-1)


def literal_gates(axes: np.ndarray,
                  angles: np.ndarray) -> list[tuple[str, tuple[int, ...], float | None]]:
    """One draw as the plain gate list (name, qubits, angle) that the static circuit encodes."""
    depth, n = np.shape(axes)
    gates: list[tuple[str, tuple[int, ...], float | None]] = [
        ("ry", (q,), float(INIT_ANGLE)) for q in range(n)]
    for layer in range(depth):
        gates += [(AXES[int(axes[layer, q])], (q,), float(angles[layer, q])) for q in range(n)]
        gates += [("cz", (q, q + 1), None) for q in range(n - 1)]
    return gates

"""Gate matrices in Cirq's conventions (global phase included) and their shift rules."""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

Array = jnp.ndarray

_I2 = np.eye(2)
_X = np.array([[0, 1], [1, 0]])
_Y = np.array([[0, -1j], [1j, 0]])
_Z = np.diag([1, -1])


def _rotation(pauli: np.ndarray) -> Callable[[Array, jnp.dtype], Array]:
    """exp(-i theta P / 2) for a Pauli (or Pauli product) P."""

    def matrix(theta: Array, dtype: jnp.dtype) -> Array:
        eye = jnp.eye(pauli.shape[0], dtype=dtype)
        p = jnp.asarray(pauli, dtype=dtype)
        half = theta.astype(jnp.zeros((), dtype).real.dtype) / 2
        return jnp.cos(half).astype(dtype) * eye - 1j * jnp.sin(half).astype(dtype) * p

    return matrix


def _power(pauli: np.ndarray) -> Callable[[Array, jnp.dtype], Array]:
    """Cirq's P**t = exp(i pi t / 2) * exp(-i pi t P / 2)."""
    rot = _rotation(pauli)

    def matrix(t: Array, dtype: jnp.dtype) -> Array:
        phase = jnp.exp(1j * jnp.pi * t / 2).astype(dtype)
        return phase * rot(jnp.pi * t, dtype)

    return matrix


def _cnot(_: Array, dtype: jnp.dtype) -> Array:
    return jnp.asarray(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], dtype=dtype
    )


def _cz(_: Array, dtype: jnp.dtype) -> Array:
    return jnp.diag(jnp.asarray([1, 1, 1, -1], dtype=dtype))


GATE_MATRICES: dict[str, Callable[[Array, jnp.dtype], Array]] = {
    "rx": _rotation(_X),
    "ry": _rotation(_Y),
    "rz": _rotation(_Z),
    "x": _power(_X),
    "y": _power(_Y),
    "z": _power(_Z),
    "xx": _power(np.kron(_X, _X)),
    "yy": _power(np.kron(_Y, _Y)),
    "zz": _power(np.kron(_Z, _Z)),
    "cnot": _cnot,
    "cz": _cz,
}
"""Gate name -> matrix(parameter, dtype); "x".."zz" are Cirq power gates, parameter = exponent."""

GATE_ARITY = {"rx": 1, "ry": 1, "rz": 1, "x": 1, "y": 1, "z": 1,
              "xx": 2, "yy": 2, "zz": 2, "cnot": 2, "cz": 2}
CONSTANT = frozenset({"cnot", "cz"})
PARAMETRIC = frozenset(GATE_MATRICES) - CONSTANT

# Two-term parameter-shift rule d f/dt = c [f(t + s) - f(t - s)]: (s, c) per gate.
# Rotations exp(-i t P/2): s = pi/2, c = 1/2.  Powers P**t = phase * R_P(pi t): s = 1/2, c = pi/2.
SHIFT_RULES = {
    name: ((np.pi / 2, 0.5) if name.startswith("r") else (0.5, np.pi / 2))
    for name in PARAMETRIC
}


def gate_matrix(name: str, param: Array | float = 0.0, dtype: jnp.dtype = jnp.complex64) -> Array:
    """The unitary of one gate, qubit 0 of the gate the most significant bit."""
    if name not in GATE_MATRICES:
        raise ValueError(f"unknown gate {name!r}; valid gates: {sorted(GATE_MATRICES)}")
    return GATE_MATRICES[name](jnp.asarray(param), dtype)

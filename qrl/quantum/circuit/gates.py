"""Gate matrices in Cirq's conventions (global phase included) and their shift rules."""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

Array = jnp.ndarray

PAULI = {"x": np.array([[0, 1], [1, 0]]), "y": np.array([[0, -1j], [1j, 0]]),
         "z": np.diag([1, -1])}
"""The one Pauli table."""
_X, _Y, _Z = PAULI["x"], PAULI["y"], PAULI["z"]

GENERATORS = {"rx": _X, "x": _X, "ry": _Y, "y": _Y, "rz": _Z, "z": _Z,
              "xx": np.kron(_X, _X), "yy": np.kron(_Y, _Y), "zz": np.kron(_Z, _Z)}
"""The Pauli string P of each parametric gate (the one table of generators)."""

POWER_GATES = frozenset({"x", "y", "z", "xx", "yy", "zz"})
"""Cirq power gates P**t = e^{i pi t/2} e^{-i pi t P/2}: a = pi, b = pi/2 below."""


def multipliers(names) -> tuple[np.ndarray, np.ndarray]:
    """Each gate's (a, b) in e^{i b t}(cos(a t/2) I - i sin(a t/2) P): rotations (1, 0),
    power gates (pi, pi/2)."""
    a = np.array([np.pi if n in POWER_GATES else 1.0 for n in names])
    b = np.array([np.pi / 2 if n in POWER_GATES else 0.0 for n in names])
    return a, b


def pauli_gates(theta: Array, a: np.ndarray, b: np.ndarray, generators, dtype) -> Array:
    """THE gate formula e^{i b t}(cos(a t/2) I - i sin(a t/2) P), one matrix per gate:
    theta, a, b [G], generators [G, d, d] -> [G, d, d]."""
    half = theta * jnp.asarray(a / 2, theta.dtype)
    phase = jnp.exp(1j * (theta * jnp.asarray(b, theta.dtype))).astype(dtype)
    gen = jnp.asarray(generators, dtype)
    eye = jnp.eye(gen.shape[-1], dtype=dtype)
    rot = (jnp.cos(half).astype(dtype)[:, None, None] * eye
           - 1j * jnp.sin(half).astype(dtype)[:, None, None] * gen)
    return phase[:, None, None] * rot


def _parametric(name: str) -> Callable[[Array, jnp.dtype], Array]:
    """matrix(t, dtype) of one parametric gate, by the gate formula."""
    a, b = multipliers([name])
    gen = GENERATORS[name][None]

    def matrix(t: Array, dtype: jnp.dtype) -> Array:
        theta = jnp.reshape(t, (1,)).astype(jnp.zeros((), dtype).real.dtype)
        return pauli_gates(theta, a, b, gen, dtype)[0]

    return matrix


def _cnot(_: Array, dtype: jnp.dtype) -> Array:
    return jnp.asarray(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], dtype=dtype
    )


def _cz(_: Array, dtype: jnp.dtype) -> Array:
    return jnp.diag(jnp.asarray([1, 1, 1, -1], dtype=dtype))


GATE_MATRICES: dict[str, Callable[[Array, jnp.dtype], Array]] = {
    **{name: _parametric(name) for name in GENERATORS},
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

"""Shared test helpers: an independent Cirq translation of qrl circuits."""

from __future__ import annotations

import numpy as np
import pytest

cirq = pytest.importorskip("cirq")


def cirq_gate(name: str, param: float | None):
    """The Cirq gate for a qrl gate name and its numeric parameter."""
    return {
        "rx": lambda t: cirq.rx(t), "ry": lambda t: cirq.ry(t), "rz": lambda t: cirq.rz(t),
        "x": lambda t: cirq.XPowGate(exponent=t), "y": lambda t: cirq.YPowGate(exponent=t),
        "z": lambda t: cirq.ZPowGate(exponent=t),
        "xx": lambda t: cirq.XXPowGate(exponent=t), "yy": lambda t: cirq.YYPowGate(exponent=t),
        "zz": lambda t: cirq.ZZPowGate(exponent=t), "cnot": lambda t: cirq.CNOT,
        "cz": lambda t: cirq.CZ,
    }[name](param)


def cirq_reference(circuit, inputs, weights):
    """(final state, readouts) of a qrl circuit simulated gate by gate in Cirq."""
    qubits = cirq.LineQubit.range(circuit.n_qubits)
    ops = [cirq_gate(name, p).on(*[qubits[i] for i in qs])
           for name, qs, p in circuit.bind(inputs, weights)]
    result = cirq.Simulator(dtype=np.complex128).simulate(cirq.Circuit(ops), qubit_order=qubits)
    state = result.final_state_vector
    readouts = []
    for zs in circuit.readouts:
        obs = cirq.PauliString({qubits[q]: cirq.Z for q in zs})
        readouts.append(obs.expectation_from_state_vector(
            state, {q: i for i, q in enumerate(qubits)}).real)
    return state, np.asarray(readouts)

"""Statevector circuits: gates, blocks, architectures, simulation and gradients."""

from qrl.quantum.architectures import ARCHITECTURES, build_circuit
from qrl.quantum.circuit import Circuit, Gate, Layer
from qrl.quantum.compile import DIFF_METHODS, compile_circuit

__all__ = [
    "ARCHITECTURES",
    "DIFF_METHODS",
    "Circuit",
    "Gate",
    "Layer",
    "build_circuit",
    "compile_circuit",
]

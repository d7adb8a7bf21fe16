"""Statevector circuits: the circuit description (circuit/), the plan every engine reads
(plan.py), the engines and their registry (engines/), and the gradients (gradients/)."""

from qrl.quantum.circuit import Circuit, Gate, Layer
from qrl.quantum.circuit.architectures import ARCHITECTURES, build_circuit
from qrl.quantum.compile import compile_circuit
from qrl.quantum.engines.registry import DIFF_METHODS, ENGINE_NAMES

__all__ = [
    "ARCHITECTURES",
    "DIFF_METHODS",
    "ENGINE_NAMES",
    "Circuit",
    "Gate",
    "Layer",
    "build_circuit",
    "compile_circuit",
]

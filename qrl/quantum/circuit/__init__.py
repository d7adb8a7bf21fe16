"""The circuit description: gates (one generator table, one gate formula), the Circuit and its
layers, the ansatz blocks, the paper's and the released architectures, and export to Cirq/QASM."""

from qrl.quantum.circuit.circuit import Block, Circuit, Gate, Layer, LayerStack

__all__ = ["Block", "Circuit", "Gate", "Layer", "LayerStack"]

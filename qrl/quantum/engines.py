"""Simulation engines behind compile_circuit: the per-op "pairs" path and the "blocks" path."""

from __future__ import annotations

from collections.abc import Callable

from qrl.quantum.adjoint import adjoint_readouts
from qrl.quantum.block_adjoint import block_adjoint_readouts
from qrl.quantum.blocked import block_angles, block_expectations, make_block_plan, run_blocks
from qrl.quantum.circuit import Circuit
from qrl.quantum.parameter_shift import parameter_shift_readouts
from qrl.quantum.simulate import expectations, layer_angles, make_plan, run_layers

METHODS = ("auto", "blocks", "pairs")
DEFAULT_BLOCK_QUBITS = 4
BLOCKS_FROM_QUBITS = 8  # "auto": below this, per-op passes win (matrix building dominates)


def single_sample(circuit: Circuit, diff: str, dtype, fuse: bool = True, method: str = "auto",
                  block_qubits: int = DEFAULT_BLOCK_QUBITS) -> Callable:
    """params[n_params] -> readouts[R] for one sample, differentiated by `diff`.

    "blocks" (blocked.py) merges ops into windows of up to `block_qubits` qubits on a real
    [2, 2^n] state; "pairs" applies each fused 4x4 op (simulate.py); "auto" picks by size.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if method == "auto":
        method = "blocks" if circuit.n_qubits >= BLOCKS_FROM_QUBITS else "pairs"
    if method == "pairs" or diff == "parameter_shift":
        plan = make_plan(circuit, fuse)
        if diff == "adjoint":
            core = adjoint_readouts(plan, dtype)
        elif diff == "parameter_shift":
            core = parameter_shift_readouts(plan, dtype)
        else:
            def core(angles):
                return expectations(plan, run_layers(plan, angles, dtype))
        return lambda params: core(layer_angles(plan, params))
    bplan = make_block_plan(circuit, fuse, block_qubits)
    if diff == "adjoint":
        core = block_adjoint_readouts(bplan, dtype)
    else:
        def core(angles):
            return block_expectations(bplan, run_blocks(bplan, angles, dtype))
    return lambda params: core(block_angles(bplan, params))



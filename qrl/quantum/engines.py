"""Simulation engines behind compile_circuit: per-op "pairs", "blocks", and "heisenberg"."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from qrl.quantum.adjoint import SweepOps, adjoint_readouts
from qrl.quantum.blocked import (
    BlockLayerOps,
    block_expectations,
    make_block_plan,
    run_blocks,
)
from qrl.quantum.circuit import Circuit
from qrl.quantum.heisenberg import split_circuit, suffix_start, with_unitary
from qrl.quantum.parameter_shift import parameter_shift_readouts
from qrl.quantum.qubitwise import qubitwise_sweep_ops
from qrl.quantum.simulate import (
    LayerPlan,
    PairLayerOps,
    expectations,
    layer_angle,
    make_plan,
    run_layers,
    split_layer_angles,
)

METHODS = ("auto", "heisenberg", "blocks", "pairs", "host")
DEFAULT_BLOCK_QUBITS = 4
BLOCKS_FROM_QUBITS = 8  # "auto": below this, per-op passes win (matrix building dominates)
HEISENBERG_BELOW_QUBITS = 7  # "auto": below this, fold the trainable suffix into one U (measured
# crossover on the 2-core CPU: 6 qubits 5.0 vs 7.1 ms gradient, 7 qubits 21.7 vs 17.4 ms;
# kept on other backends too: unmeasured there, dense d x d products suit them)


def statevector_method(n_qubits: int) -> str:
    """The statevector engine "auto" uses at this size: "blocks" or "pairs"."""
    return "blocks" if n_qubits >= BLOCKS_FROM_QUBITS else "pairs"


def auto_method(circuit: Circuit) -> str:
    """"heisenberg" for few qubits when the circuit ends in weight-only layers after at
    least one input layer, else the statevector engine for its size (any backend)."""
    start = suffix_start(circuit)
    if circuit.n_qubits < HEISENBERG_BELOW_QUBITS and start:
        return "heisenberg"
    return statevector_method(circuit.n_qubits)


def _sweep_ops(circuit: Circuit, dtype, fuse: bool, method: str,
               block_qubits: int) -> tuple[SweepOps, tuple[LayerPlan, ...]]:
    """The chosen engine's single-sample pieces and its layer plans."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if method == "auto":
        method = auto_method(circuit)
    if method == "heisenberg":
        start = suffix_start(circuit)
        if start is None:
            raise ValueError(f"{circuit.name}: the last layer reads inputs, so there is no "
                             "trainable suffix to fold into one unitary")
        prefix, suffix = split_circuit(circuit, start)
        inner = statevector_method(circuit.n_qubits)
        found = qubitwise_sweep_ops(prefix, dtype)
        if found is not None:
            inner = "qubitwise"
        else:
            found = _sweep_ops(prefix, dtype, fuse, inner, block_qubits)
        return with_unitary(*found, suffix, dtype, inner == "blocks", fuse)
    if method == "pairs":
        plan = make_plan(circuit, fuse)
        ops = SweepOps(
            run=lambda angles: run_layers(plan, angles, dtype),
            expectations=lambda psi: expectations(plan, psi),
            weight=lambda psi, w: psi * w.reshape(psi.shape).astype(psi.dtype),
            signs=plan.signs,
            layers=tuple(PairLayerOps(lp, dtype) for lp in plan.layers))
        return ops, plan.layers
    bplan = make_block_plan(circuit, fuse, block_qubits)
    ops = SweepOps(
        run=lambda angles: run_blocks(bplan, angles, dtype),
        expectations=lambda s: block_expectations(bplan, s),
        weight=lambda s, w: s * w.astype(s.dtype)[None],
        signs=bplan.signs,
        layers=tuple(BlockLayerOps(bl, bplan.n_qubits, dtype) for bl in bplan.layers))
    return ops, tuple(bl.layer for bl in bplan.layers)


def batched_readouts(circuit: Circuit, diff: str, dtype, fuse: bool = True,
                     method: str = "auto", block_qubits: int = DEFAULT_BLOCK_QUBITS) -> Callable:
    """(inputs[B, n_in], weights[n_w]) -> readouts[B, R], differentiated by `diff`.

    "blocks" (blocked.py) merges ops into windows of up to `block_qubits` qubits on a real
    [2, 2^n] state; "pairs" applies each fused 4x4 op (simulate.py); "heisenberg"
    (heisenberg.py) folds the weight-only suffix into one 2^n x 2^n unitary per batch and
    simulates only the encoding per sample; "host" (host_engine.py, CPU, adjoint only) runs
    the state work in compiled numba loops through a callback; "auto" picks by size
    (`auto_method`; never "host" for now).
    Layers that read only weights build their matrices once per batch.
    """
    n_in = circuit.n_inputs
    if method == "host":  # opt-in, CPU only (host_engine.py; not in "auto" yet, issue 15)
        if diff != "adjoint":
            raise ValueError("method 'host' computes the adjoint gradient only: use "
                             "diff='adjoint', or another method for this diff")
        if jax.default_backend() != "cpu":
            raise ValueError(f"method 'host' runs on the CPU backend only (this one is "
                             f"{jax.default_backend()!r}): use method='auto'")
        from qrl.quantum.host_engine import host_readouts
        return host_readouts(circuit, dtype, fuse)
    if diff == "parameter_shift":
        plan = make_plan(circuit, fuse)
        core = parameter_shift_readouts(plan, dtype)
        single = lambda i, w: core(split_layer_angles(plan.layers, n_in, i, w))  # noqa: E731
        return jax.vmap(single, in_axes=(0, None))
    ops, layers = _sweep_ops(circuit, dtype, fuse, method, block_qubits)
    if diff != "adjoint":
        single = lambda i, w: ops.expectations(  # noqa: E731
            ops.run(split_layer_angles(layers, n_in, i, w)))
        return jax.vmap(single, in_axes=(0, None))
    shared = tuple(not lp.reads_inputs(n_in) for lp in layers)
    if shared and all(shared):  # no layer reads inputs: the first carries the batch axis
        shared = (False, *shared[1:])
    core = adjoint_readouts(ops, shared)

    def run(inputs: jnp.ndarray, weights: jnp.ndarray) -> jnp.ndarray:
        angles = tuple(
            layer_angle(lp, n_in, None, weights) if s
            else jax.vmap(lambda i, lp=lp: layer_angle(lp, n_in, i, weights))(inputs)
            for lp, s in zip(layers, shared, strict=True))
        return core(angles)

    return run

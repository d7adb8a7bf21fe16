"""Build an engine's batched readouts: `batched_readouts(circuit, diff, dtype, engine=...)`
runs the engine the registry resolves ("auto" through registry.choose)."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from qrl.quantum.circuit import Circuit
from qrl.quantum.engines.blocks import (
    BlockLayerOps,
    block_expectations,
    make_block_plan,
    run_blocks,
)
from qrl.quantum.engines.heisenberg import split_circuit, suffix_start, with_unitary
from qrl.quantum.engines.pairs import pairs_sweep_ops
from qrl.quantum.engines.qubitwise import qubitwise_sweep_ops
from qrl.quantum.engines.registry import BLOCKS_FROM_QUBITS, check
from qrl.quantum.gradients.adjoint import SweepOps, adjoint_readouts
from qrl.quantum.gradients.parameter_shift import parameter_shift_readouts
from qrl.quantum.plan import LayerPlan, layer_angle, make_plan, split_layer_angles

DEFAULT_BLOCK_QUBITS = 4


def statevector_engine(n_qubits: int) -> str:
    """The statevector engine for this size inside heisenberg's prefix: "blocks" or "pairs"."""
    return "blocks" if n_qubits >= BLOCKS_FROM_QUBITS else "pairs"


def _sweep_ops(circuit: Circuit, dtype, fuse: bool, engine: str,
               block_qubits: int) -> tuple[SweepOps, tuple[LayerPlan, ...]]:
    """A resolved statevector engine's single-sample pieces and its layer plans."""
    if engine == "heisenberg":
        start = suffix_start(circuit)
        if start is None:
            raise ValueError(f"{circuit.name}: the last layer reads inputs, so there is no "
                             "trainable suffix to fold into one unitary")
        prefix, suffix = split_circuit(circuit, start)
        inner = statevector_engine(circuit.n_qubits)
        found = qubitwise_sweep_ops(prefix, dtype)
        if found is not None:
            inner = "qubitwise"
        else:
            found = _sweep_ops(prefix, dtype, fuse, inner, block_qubits)
        return with_unitary(*found, suffix, dtype, inner == "blocks", fuse)
    if engine == "pairs":
        plan = make_plan(circuit, fuse)
        return pairs_sweep_ops(plan, dtype), plan.layers
    bplan = make_block_plan(circuit, fuse, block_qubits)
    ops = SweepOps(
        run=lambda angles: run_blocks(bplan, angles, dtype),
        expectations=lambda s: block_expectations(bplan, s),
        weight=lambda s, w: s * w.astype(s.dtype)[None],
        signs=bplan.signs,
        layers=tuple(BlockLayerOps(bl, bplan.n_qubits, dtype) for bl in bplan.layers))
    return ops, tuple(bl.layer for bl in bplan.layers)


def batched_readouts(circuit: Circuit, diff: str, dtype, fuse: bool = True,
                     engine: str = "auto", block_qubits: int = DEFAULT_BLOCK_QUBITS) -> Callable:
    """(inputs[B, n_in], weights[n_w]) -> readouts[B, R] (exact), differentiated by `diff`.

    `engine` (registry.ENGINES; "auto" resolved by registry.choose for this backend):
    "blocks" merges ops into windows of up to `block_qubits` qubits on a real [2, 2^n]
    state; "pairs" applies each fused 4x4 op; "heisenberg" folds the weight-only suffix
    into one 2^n x 2^n unitary per batch and simulates only the encoding per sample;
    "host" (CPU, adjoint only) runs the state work in compiled numba loops through XLA FFI
    handlers. Layers that read only weights build their matrices once per batch. An
    unsupported combination is a ConfigError (registry.check).
    """
    engine = check(engine, circuit, jax.default_backend(), diff)
    n_in = circuit.n_inputs
    if engine == "host":
        from qrl.quantum.engines.host import host_readouts
        return host_readouts(circuit, dtype, fuse)
    if diff == "parameter_shift":  # engine "pairs" (the registry allows no other)
        plan = make_plan(circuit, fuse)
        core = parameter_shift_readouts(plan, dtype)
        single = lambda i, w: core(split_layer_angles(plan.layers, n_in, i, w))  # noqa: E731
        return jax.vmap(single, in_axes=(0, None))
    ops, layers = _sweep_ops(circuit, dtype, fuse, engine, block_qubits)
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

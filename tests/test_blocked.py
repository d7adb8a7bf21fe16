"""The blocked engine against Cirq and against the per-op engine, readouts and gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.quantum import build_circuit
from qrl.quantum.circuit.random_circuits import random_circuit
from qrl.quantum.engines.blocks import group_ops, make_block_plan
from qrl.quantum.engines.readouts import batched_readouts

from conftest import cirq_reference


def batched(circuit, diff, method, k):
    return batched_readouts(circuit, diff, jnp.complex64, True, method, k)


def values(circuit, batch, seed):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(-np.pi, np.pi, (batch, circuit.n_inputs)), jnp.float32),
            jnp.asarray(rng.uniform(0, 2 * np.pi, circuit.n_weights), jnp.float32))


def test_grouping_keeps_windows_and_order():
    pairs = ((0, 1), (5, 6), (1, 2), (2, 3), (6, 0), (3, 4))
    blocks = group_ops(pairs, 3)
    assert sorted(o for b in blocks for o in b.ops) == list(range(len(pairs)))
    for b in blocks:
        touched = {q for o in b.ops for q in pairs[o]}
        assert touched <= set(b.qubits)
        assert b.is_window == (len(b.qubits) <= 3 and b.qubits[-1] - b.qubits[0] < 3)
    # (6, 0) spans the whole register: it stays a lone pair
    assert any(b.qubits == (0, 6) and b.ops == (4,) for b in blocks)


@pytest.mark.parametrize("arch,n,k", [
    pytest.param("released", 5, 2, marks=pytest.mark.slow),  # CI time: ~60 s of compile
    pytest.param("paper", 6, 3, marks=pytest.mark.slow),
    pytest.param("paper", 6, 4, marks=pytest.mark.slow),
    pytest.param("paper", 5, 5, marks=pytest.mark.slow),
])
def test_blocks_match_cirq_and_gradients(arch, n, k):
    circuit = build_circuit(arch, n, 4)
    inputs, weights = values(circuit, 2, seed=n + k)
    out = batched(circuit, "adjoint", "blocks", k)(inputs, weights)
    for b in range(2):
        _, ref = cirq_reference(circuit, np.asarray(inputs[b]), np.asarray(weights))
        np.testing.assert_allclose(np.asarray(out[b]), ref, atol=5e-5)
    c = jnp.asarray(np.random.default_rng(1).normal(size=circuit.n_readouts), jnp.float32)
    grads = {}
    for method, diff in (("blocks", "adjoint"), ("blocks", "backprop"), ("pairs", "adjoint")):
        run = batched(circuit, diff, method, k)
        grads[method, diff] = jax.grad(lambda i, w, run=run: (run(i, w) @ c).sum(),
                                       argnums=(0, 1))(inputs, weights)
    ref_i, ref_w = grads["pairs", "adjoint"]
    assert float(jnp.abs(ref_w).max()) > 1e-3
    for key in (("blocks", "adjoint"), ("blocks", "backprop")):
        np.testing.assert_allclose(grads[key][0], ref_i, atol=2e-4, err_msg=str(key))
        np.testing.assert_allclose(grads[key][1], ref_w, atol=2e-4, err_msg=str(key))


@pytest.mark.slow  # out of make test (CI time): ~80 s of compile
def test_random_circuit_blocks_with_distant_pairs():
    circuit = random_circuit(5, n_gates=16, repeats=2, seed=11, n_readouts=2)
    plan = make_block_plan(circuit, block_qubits=3)
    assert any(not b.is_window for bl in plan.layers for b in bl.blocks)  # six-axis path used
    inputs, weights = values(circuit, 1, seed=3)
    out = batched(circuit, "adjoint", "blocks", 3)(inputs, weights)[0]
    _, ref = cirq_reference(circuit, np.asarray(inputs[0]), np.asarray(weights))
    np.testing.assert_allclose(np.asarray(out), ref, atol=5e-5)
    g = jax.grad(lambda w: batched(circuit, "adjoint", "blocks", 3)(inputs, w).sum())(weights)
    g_ref = jax.grad(lambda w: batched(circuit, "backprop", "pairs", 3)(inputs, w).sum())(weights)
    np.testing.assert_allclose(g, g_ref, atol=2e-4)

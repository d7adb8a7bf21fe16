"""Adjoint, parameter shift and backprop agree, for inputs and weights, under vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from qrl.quantum import build_circuit, compile_circuit
from qrl.quantum.circuit import LayerStack
from qrl.quantum.circuit.ansatz import hea_layer
from qrl.quantum.circuit.random_circuits import random_circuit

from conftest import cirq_reference


def values(circuit, batch, seed, dtype=jnp.float32):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(-np.pi, np.pi, (batch, circuit.n_inputs)), dtype),
            jnp.asarray(rng.uniform(0, 2 * np.pi, circuit.n_weights), dtype))


def all_grads(circuit, inputs, weights, dtype=jnp.complex64):
    """d(sum_k c_k readout_k)/d(inputs, weights) per method, with random cotangent c."""
    c = jnp.asarray(np.random.default_rng(7).normal(size=circuit.n_readouts), inputs.dtype)
    out = {}
    for diff in ("backprop", "adjoint", "parameter_shift"):
        run = compile_circuit(circuit, diff, dtype)
        f = jax.jit(jax.grad(lambda i, w, run=run: (run(i, w) @ c).sum(), argnums=(0, 1)))
        out[diff] = f(inputs, weights)
    return out


def assert_agree(grads, rtol):
    ref_i, ref_w = grads["backprop"]
    scale_i = float(jnp.abs(ref_i).max())
    scale_w = float(jnp.abs(ref_w).max())
    assert scale_i > 1e-3 and scale_w > 1e-3  # a gradient that could be wrong
    for diff in ("adjoint", "parameter_shift"):
        gi, gw = grads[diff]
        np.testing.assert_allclose(gi, ref_i, atol=rtol * scale_i, err_msg=diff)
        np.testing.assert_allclose(gw, ref_w, atol=rtol * scale_w, err_msg=diff)


@pytest.mark.parametrize("arch,n,actions", [
    pytest.param("paper", 5, 4, marks=pytest.mark.slow),  # CI time; test_heisenberg checks it
    pytest.param("released", 5, 4, marks=pytest.mark.slow),
    pytest.param("paper", 5, 6, marks=pytest.mark.slow),
    pytest.param("paper", 6, 4, marks=pytest.mark.slow),
    pytest.param("paper", 10, 4, marks=pytest.mark.slow),  # auto's adjoint: host to 13 qubits
])
def test_paper_circuits_complex64(arch, n, actions):
    circuit = build_circuit(arch, n, actions)
    inputs, weights = values(circuit, 3, seed=n)
    assert_agree(all_grads(circuit, inputs, weights), 1e-4)


def test_random_circuit_complex128_and_finite_difference():
    with jax.enable_x64(True):
        circuit = random_circuit(4, n_gates=14, repeats=3, seed=3)
        inputs, weights = values(circuit, 2, seed=1, dtype=jnp.float64)
        grads = all_grads(circuit, inputs, weights, jnp.complex128)
        assert_agree(grads, 1e-9)
        # and an independent check: central differences of Cirq's readouts
        c = np.random.default_rng(7).normal(size=circuit.n_readouts)
        w = np.asarray(weights)
        eps = 1e-6
        for j in (0, circuit.n_weights - 1):
            wp, wm = w.copy(), w.copy()
            wp[j] += eps
            wm[j] -= eps
            fd = sum((cirq_reference(circuit, np.asarray(inputs[b]), wp)[1]
                      - cirq_reference(circuit, np.asarray(inputs[b]), wm)[1]) @ c
                     for b in range(2)) / (2 * eps)
            assert np.isclose(float(grads["adjoint"][1][j]), fd, atol=1e-5)


@pytest.mark.slow  # out of make test (CI time): ~35 s; random circuits stay in the FD test
@settings(max_examples=4, deadline=None)
@given(n=st.integers(1, 4), n_gates=st.integers(1, 10), repeats=st.integers(1, 3),
       seed=st.integers(0, 10_000))
@example(n=2, n_gates=1, repeats=1, seed=160)  # its input block has no parametric gate
def test_random_circuits_property(n, n_gates, repeats, seed):
    circuit = random_circuit(n, n_gates, repeats, seed, n_readouts=2 if n > 1 else 1)
    inputs, weights = values(circuit, 2, seed)
    grads = all_grads(circuit, inputs, weights)
    ref_i, ref_w = grads["backprop"]
    for diff in ("adjoint", "parameter_shift"):
        np.testing.assert_allclose(grads[diff][0], ref_i, atol=2e-4)
        np.testing.assert_allclose(grads[diff][1], ref_w, atol=2e-4)
    # readouts against Cirq too
    _, ref = cirq_reference(circuit, np.asarray(inputs[0]), np.asarray(weights))
    out = compile_circuit(circuit)(inputs[:1], weights)[0]
    np.testing.assert_allclose(np.asarray(out), ref, atol=5e-5)


@pytest.mark.parametrize("n", [2, 8])  # pairs and blocks engines
def test_circuit_without_inputs_keeps_the_batch(n):
    """No layer reads inputs (every layer shared by the batch): readouts still [B, R]."""
    seed = next(s for s in range(500) if random_circuit(n, 1, 1, s).n_inputs == 0)
    circuit = random_circuit(n, 1, 1, seed)
    inputs, weights = values(circuit, 3, seed)
    out = compile_circuit(circuit, "adjoint")(inputs, weights)
    assert out.shape == (3, circuit.n_readouts)
    np.testing.assert_allclose(out, compile_circuit(circuit, "backprop")(inputs, weights),
                               atol=1e-5)
    grads = all_grads(circuit, inputs, weights)
    np.testing.assert_allclose(grads["adjoint"][1], grads["backprop"][1], atol=2e-4)


def test_gradients_under_vmap_over_seeds():
    circuit = build_circuit("paper", 4, 4)
    inputs, _ = values(circuit, 2, seed=0)
    weights = jax.random.uniform(jax.random.PRNGKey(1), (3, circuit.n_weights))
    per_seed = {}
    for diff in ("backprop", "adjoint"):
        run = compile_circuit(circuit, diff)
        g = jax.vmap(jax.grad(lambda w, run=run: run(inputs, w).sum()))
        per_seed[diff] = jax.jit(g)(weights)
    np.testing.assert_allclose(per_seed["adjoint"], per_seed["backprop"], atol=1e-4)
    assert not np.allclose(per_seed["adjoint"][0], per_seed["adjoint"][1])


def deep_circuit(n, depth):
    stack = LayerStack(n)
    stack.add("enc", [(hea_layer(range(n)), "input")])
    stack.add("hea", [(hea_layer(range(n)), "weight")], repeats=depth)
    return stack.build(((0,),), f"deep{depth}")


def grad_temp_bytes(circuit, diff):
    run = compile_circuit(circuit, diff)
    inputs, weights = values(circuit, 8, seed=0)
    g = jax.jit(jax.grad(lambda i, w: run(i, w).sum(), argnums=(0, 1)))
    stats = g.lower(inputs, weights).compile().memory_analysis()
    return stats.temp_size_in_bytes


STATE_BYTES = 8 * 2**10 * 8  # 10 qubits, 8 samples, complex64: 64 KiB


def test_adjoint_memory_does_not_grow_with_depth():
    shallow = grad_temp_bytes(deep_circuit(10, 4), "adjoint")
    deep = grad_temp_bytes(deep_circuit(10, 64), "adjoint")
    # 60 more layers add only their angles (per sample), far less than a state per layer
    assert (deep - shallow) / 60 < STATE_BYTES / 4


@pytest.mark.slow  # out of make test (CI time): the control, that the measure sees states
def test_backprop_memory_grows_a_state_per_layer():
    shallow = grad_temp_bytes(deep_circuit(10, 4), "backprop")
    deep = grad_temp_bytes(deep_circuit(10, 64), "backprop")
    assert (deep - shallow) / 60 > STATE_BYTES  # the reference stores states


@pytest.mark.slow  # make test-slow (CI time); test_host_engine's mixed layers stay fast
@pytest.mark.parametrize("method", ["pairs", "blocks"])
def test_mixed_constant_and_repeated_input_layers(method):
    """Layers reading inputs and weights together, constant-only layers, repeated input
    layers: the batched adjoint (shared weight layers) agrees with backprop."""
    from qrl.quantum.circuit import Block, Gate
    from qrl.quantum.circuit.random_circuits import random_block
    from qrl.quantum.engines.readouts import batched_readouts

    rng = np.random.default_rng(3)
    stack = LayerStack(5)
    stack.add("mixed", [(random_block(5, 8, rng), "input"), (random_block(5, 8, rng), "weight")])
    cnots = Block("cnots", (Gate("cnot", (0, 1)), Gate("cnot", (3, 2))), 0)
    stack.add("constant", [(cnots, "weight")])
    stack.add("weights", [(random_block(5, 8, rng), "weight")], repeats=2)
    stack.add("inputs", [(random_block(5, 6, rng), "input")], repeats=2)
    circuit = stack.build(((0,), (1, 2), (4,)), "mixed")
    inputs, weights = values(circuit, 3, 11)
    c = jnp.asarray([0.3, -1.1, 0.7], jnp.float32)
    grads = {}
    for diff in ("backprop", "adjoint"):
        run = batched_readouts(circuit, diff, jnp.complex64, True, method, 3)
        f = jax.jit(jax.grad(lambda i, w, run=run: (run(i, w) @ c).sum(), argnums=(0, 1)))
        grads[diff] = f(inputs, weights)
    for ref, got in zip(grads["backprop"], grads["adjoint"], strict=True):
        scale = float(jnp.abs(ref).max())
        assert scale > 1e-3
        np.testing.assert_allclose(got, ref, atol=1e-4 * scale)

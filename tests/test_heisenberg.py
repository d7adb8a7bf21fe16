"""The Heisenberg engine (trainable suffix as one unitary, qubitwise encoding) against Cirq
and against the statevector engines: readouts and gradients, inputs and weights."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.quantum import build_circuit, compile_circuit
from qrl.quantum.circuit import LayerStack
from qrl.quantum.circuit.ansatz import hea_layer
from qrl.quantum.engines.heisenberg import suffix_start
from qrl.quantum.engines.qubitwise import make_qubitwise_plan
from qrl.quantum.engines.readouts import batched_readouts
from qrl.quantum.engines.registry import choose
from qrl.quantum.engines.unitary import schedule

from conftest import cirq_reference


def values(circuit, batch, seed, dtype=jnp.float32):
    rng = np.random.default_rng(seed)
    return (jnp.asarray(rng.uniform(-np.pi, np.pi, (batch, circuit.n_inputs)), dtype),
            jnp.asarray(rng.uniform(0, 2 * np.pi, circuit.n_weights), dtype))


def heisenberg(circuit, diff="adjoint", dtype=jnp.complex64):
    return batched_readouts(circuit, diff, dtype, True, "heisenberg")


def grads(run, inputs, weights, c):
    return jax.jit(jax.grad(lambda i, w: (run(i, w) @ c).sum(), argnums=(0, 1)))(inputs, weights)


CASES = [("paper", 4, 4, "Q"), ("paper", 5, 4, "Q"), ("paper", 5, 6, "Q"), ("paper", 5, 4, "D"),
         ("released", 5, 4, "Q"), ("released", 6, 4, "D"), ("paper", 6, 4, "D"),
         ("released", 8, 4, "Q"), ("paper", 7, 4, "Q")]


@pytest.mark.parametrize("arch,n,actions,output", CASES)
def test_readouts_match_cirq(arch, n, actions, output):
    circuit = build_circuit(arch, n, actions, output)
    inputs, weights = values(circuit, 3, seed=n + actions)
    out = np.asarray(jax.jit(heisenberg(circuit))(inputs, weights))
    for b in range(3):
        _, ref = cirq_reference(circuit, np.asarray(inputs[b]), np.asarray(weights))
        np.testing.assert_allclose(out[b], ref, atol=1e-4)


@pytest.mark.slow  # out of make test (CI time): there the engine's adjoint and shift rule
# meet jax.grad through the D5Q model (test_models), and its readouts meet Cirq (above)
@pytest.mark.parametrize("arch,n,actions,output", [CASES[1], CASES[4], CASES[3], CASES[5]])
def test_gradients_match_statevector_engine(arch, n, actions, output):
    circuit = build_circuit(arch, n, actions, output)
    inputs, weights = values(circuit, 4, seed=n)
    c = jnp.asarray(np.random.default_rng(1).normal(size=circuit.n_readouts), jnp.float32)
    ref = grads(batched_readouts(circuit, "backprop", jnp.complex64, True, "pairs"),
                inputs, weights, c)
    for diff in ("adjoint", "backprop"):
        got = grads(heisenberg(circuit, diff), inputs, weights, c)
        for r, g in zip(ref, got, strict=True):
            scale = float(jnp.abs(r).max())
            assert scale > 1e-3
            np.testing.assert_allclose(g, r, atol=1e-4 * scale, err_msg=diff)


@pytest.mark.slow  # complex128 compiles every engine again: the slowest test of make test
@pytest.mark.parametrize("arch,output", [("released", "D")])
def test_complex128_against_cirq_and_finite_differences(arch, output):
    with jax.enable_x64(True):
        circuit = build_circuit(arch, 5, 4, output)
        inputs, weights = values(circuit, 2, seed=3, dtype=jnp.float64)
        out = np.asarray(heisenberg(circuit, dtype=jnp.complex128)(inputs, weights))
        c = np.random.default_rng(2).normal(size=circuit.n_readouts)
        for b in range(2):
            _, ref = cirq_reference(circuit, np.asarray(inputs[b]), np.asarray(weights))
            np.testing.assert_allclose(out[b], ref, atol=1e-9)
        g_adj = grads(heisenberg(circuit, "adjoint", jnp.complex128), inputs, weights,
                      jnp.asarray(c))
        g_bp = grads(batched_readouts(circuit, "backprop", jnp.complex128, True, "pairs"),
                     inputs, weights, jnp.asarray(c))
        for r, g in zip(g_bp, g_adj, strict=True):
            np.testing.assert_allclose(g, r, atol=1e-9)
        eps = 1e-6  # one input and one weight by central differences of Cirq's readouts
        i0, w = np.asarray(inputs[0]), np.asarray(weights)
        for which, j in (("input", 1), ("weight", circuit.n_weights - 1)):
            plus, minus = (i0.copy(), w.copy()), (i0.copy(), w.copy())
            k = 0 if which == "input" else 1
            plus[k][j] += eps
            minus[k][j] -= eps
            fd = (cirq_reference(circuit, *plus)[1] - cirq_reference(circuit, *minus)[1]) @ c
            got = g_adj[0][0, j] if which == "input" else None
            if which == "weight":  # the batch sums weight gradients: take sample 0 alone
                got = grads(heisenberg(circuit, "adjoint", jnp.complex128), inputs[:1],
                            weights, jnp.asarray(c))[1][j]
            assert np.isclose(float(got), fd / (2 * eps), atol=1e-6), which


def auto_method(circuit):
    """The engine "auto" picks off the CPU (on the CPU, small circuits take "host")."""
    return choose(circuit, "gpu", "adjoint")


def test_auto_uses_it_where_a_suffix_folds():
    assert auto_method(build_circuit("paper", 5, 4, "Q")) == "heisenberg"
    assert auto_method(build_circuit("paper", 10, 4, "Q")) == "blocks"
    assert suffix_start(build_circuit("paper", 5, 4, reupload=True)) == 3  # after re-upload
    enc = LayerStack(5)
    enc.add("enc", [(hea_layer(range(5)), "input")])
    assert suffix_start(enc.build(((0,),), "enc")) is None  # nothing to fold
    assert auto_method(enc.build(((0,),), "enc")) == "pairs"


@pytest.mark.slow  # out of make test (CI time): test_models checks the three methods on D5Q,
# whose circuit takes this engine
def test_the_three_methods_agree_on_it():
    circuit = build_circuit("paper", 5, 4, "Q")
    assert auto_method(circuit) == "heisenberg"
    inputs, weights = values(circuit, 3, seed=5)
    c = jnp.asarray(np.random.default_rng(7).normal(size=circuit.n_readouts), jnp.float32)
    out = {d: grads(compile_circuit(circuit, d), inputs, weights, c)
           for d in ("backprop", "adjoint", "parameter_shift")}
    for d in ("adjoint", "parameter_shift"):
        for r, g in zip(out["backprop"], out[d], strict=True):
            np.testing.assert_allclose(g, r, atol=1e-4 * float(jnp.abs(r).max()), err_msg=d)


@pytest.mark.slow  # out of make test (CI time): vmap is checked in test_gradients
def test_under_vmap_over_seeds_and_tfq_sorted():
    circuit = build_circuit("released", 5, 4, "Q", symbol_order="tfq_sorted")
    inputs, _ = values(circuit, 2, seed=0)
    weights = jax.random.uniform(jax.random.PRNGKey(1), (3, circuit.n_weights))
    per_seed = {}
    for label, run in (("heis", heisenberg(circuit)),
                       ("ref", batched_readouts(circuit, "backprop", jnp.complex64, True,
                                                "pairs"))):
        f = jax.vmap(jax.grad(lambda w, run=run: run(inputs, w).sum()))
        per_seed[label] = jax.jit(f)(weights)
        outs = jax.jit(jax.vmap(run, in_axes=(None, 0)))(inputs, weights)
        _, ref = cirq_reference(circuit, np.asarray(inputs[1]), np.asarray(weights[2]))
        np.testing.assert_allclose(outs[2, 1], ref, atol=1e-4)
    np.testing.assert_allclose(per_seed["heis"], per_seed["ref"], atol=1e-4)


def test_qubitwise_layer_ops_and_moments():
    circuit = build_circuit("paper", 5, 4, "Q")
    plan = make_qubitwise_plan(circuit, jnp.complex64)
    assert plan is None  # QCNN's two-qubit powers are not qubitwise
    enc = LayerStack(5)
    enc.add("enc", [(hea_layer(range(5)), "input")])
    ql = make_qubitwise_plan(enc.build(((0,),), "enc"), jnp.complex64).ops[0].ql
    # rotations merge per qubit; CNOT(0,1), CNOT(3,4) and the ladder become two gathers
    assert ql.kinds.count("perm") == 2 and ql.kinds.count("u") == 7
    assert schedule([(0, 1), (2, 3), (1, 2), (3, 4), (0, 4)]) == [[0, 1], [2, 3], [4]]


def adjoint_temp_bytes(depth, n=7, batch=64):
    stack = LayerStack(n)
    stack.add("enc", [(hea_layer(range(n)), "input")], repeats=depth)
    stack.add("hea", [(hea_layer(range(n)), "weight")], repeats=2)
    circuit = stack.build(((0,),), f"enc{depth}")
    run = heisenberg(circuit)
    inputs, weights = values(circuit, batch, seed=0)
    g = jax.jit(jax.grad(lambda i, w: run(i, w).sum(), argnums=(0, 1)))
    return g.lower(inputs, weights).compile().memory_analysis().temp_size_in_bytes


@pytest.mark.slow  # compiles several depths
def test_adjoint_memory_flat_in_encoding_depth():
    state_bytes = 64 * 2**7 * 8  # a batch of 64 complex64 states: 64 KiB
    shallow, deep = adjoint_temp_bytes(2), adjoint_temp_bytes(34)
    # 32 more encoding layers add only their angles per sample (36 x 4 B x 64 = 9 KiB,
    # about twice: inputs and scaled angles), well under a state per layer; backprop
    # would hold one state per op (9 per layer)
    assert (deep - shallow) / 32 < state_bytes / 2

"""The re-uploading circuit (model.md §8) against an independent Cirq build, and its gradients."""

import cirq
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.quantum import build_circuit, compile_circuit
from qrl.quantum.compile import final_state


def cirq_reuploading(x: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(state, <Z_i> of every qubit) of docs/model.md §8's circuit, written from the spec in Cirq:
    x[l, i] encoding angles, t[l, i, k] variational angles (L + 1 layers of them)."""
    n_layers, n = x.shape
    q = cirq.LineQubit.range(n)
    ops = []
    for layer in range(n_layers + 1):
        for i in range(n):
            ops += [cirq.rx(t[layer, i, 0]).on(q[i]), cirq.ry(t[layer, i, 1]).on(q[i]),
                    cirq.rz(t[layer, i, 2]).on(q[i])]
        if layer == n_layers:
            break
        ops += [cirq.CZ(q[i], q[i + 1]) for i in range(n - 1)]
        if n > 2:
            ops.append(cirq.CZ(q[0], q[n - 1]))
        ops += [cirq.rx(x[layer, i]).on(q[i]) for i in range(n)]
    state = cirq.Simulator(dtype=np.complex128).simulate(
        cirq.Circuit(ops), qubit_order=q).final_state_vector
    z = [cirq.Z(q[i]).expectation_from_state_vector(state, {b: j for j, b in enumerate(q)}).real
         for i in range(n)]
    return state, np.asarray(z)


def spec_values(n: int, layers: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (layers, n)),
            rng.uniform(0, 2 * np.pi, (layers + 1, n, 3)))


@pytest.mark.parametrize("n,layers", [(2, 1), (2, 5), (3, 2), (4, 1), (5, 2),
                                      pytest.param(4, 5, marks=pytest.mark.slow)])
def test_state_and_both_readouts_match_cirq(n, layers):
    x, t = spec_values(n, layers, seed=10 * n + layers)
    circuit = build_circuit("reupload", n, 2, "D", layers=layers)
    assert (circuit.n_inputs, circuit.n_weights) == (n * layers, 3 * n * (layers + 1))
    inputs, weights = x.reshape(-1), t.reshape(-1)  # x[l, i] = l*n + i; t[l, i, k] row-major
    ref_state, ref_z = cirq_reuploading(x, t)
    np.testing.assert_allclose(np.asarray(final_state(circuit, inputs, weights)), ref_state,
                               atol=5e-5)
    for output, width in (("D", n), ("Q", 2)):
        c = build_circuit("reupload", n, 2, output, layers=layers)
        z = compile_circuit(c)(jnp.asarray(inputs[None], jnp.float32),
                               jnp.asarray(weights, jnp.float32))[0]
        np.testing.assert_allclose(np.asarray(z), ref_z[:width], atol=5e-5)


@pytest.mark.parametrize("n,layers", [(3, 1), pytest.param(2, 2, marks=pytest.mark.slow),
                                      pytest.param(4, 2, marks=pytest.mark.slow)])
def test_gradients_agree_across_methods_and_with_finite_differences(n, layers):
    circuit = build_circuit("reupload", n, 2, "D", layers=layers)
    rng = np.random.default_rng(n)
    with jax.enable_x64(True):
        inputs = jnp.asarray(rng.uniform(-np.pi, np.pi, (2, circuit.n_inputs)))
        weights = jnp.asarray(rng.uniform(0, 2 * np.pi, circuit.n_weights))
        c = jnp.asarray(rng.normal(size=n))
        grads = {}
        for diff in ("backprop", "adjoint", "parameter_shift"):
            run = compile_circuit(circuit, diff, jnp.complex128)
            f = jax.grad(lambda i, w, run=run: (run(i, w) @ c).sum(), argnums=(0, 1))
            grads[diff] = f(inputs, weights)
        # central differences of the independent Cirq build
        def cost(i, w):
            return sum(cirq_reuploading(np.asarray(i[b]).reshape(layers, n),
                                        np.asarray(w).reshape(layers + 1, n, 3))[1] @ c
                       for b in range(2))

        eps = 1e-6
        fd_w = []
        for j in (0, circuit.n_weights // 2, circuit.n_weights - 1):
            e = np.zeros(circuit.n_weights)
            e[j] = eps
            fd_w.append((j, (cost(inputs, weights + e) - cost(inputs, weights - e)) / (2 * eps)))
        e = np.zeros(circuit.n_inputs)
        e[-1] = eps
        fd_x = (cost(inputs.at[1].add(e), weights) - cost(inputs.at[1].add(-e), weights)) / (
            2 * eps)
        ref_i, ref_w = grads["backprop"]
        assert float(jnp.abs(ref_w).max()) > 1e-3 and float(jnp.abs(ref_i).max()) > 1e-3
        for diff, (gi, gw) in grads.items():
            np.testing.assert_allclose(gi, ref_i, atol=1e-9, err_msg=diff)
            np.testing.assert_allclose(gw, ref_w, atol=1e-9, err_msg=diff)
            for j, fd in fd_w:
                assert np.isclose(float(gw[j]), fd, atol=1e-6), (diff, j)
            assert np.isclose(float(gi[1, -1]), fd_x, atol=1e-6), diff


def test_sizes_and_bad_input():
    assert build_circuit("reupload", 4, 2, "D", layers=5).n_weights == 3 * 4 * 6
    assert build_circuit("reupload", 4, 2, "Q", layers=5).readouts == ((0,), (1,))
    with pytest.raises(ValueError, match="at least 6 qubits"):
        build_circuit("reupload", 4, 6, "Q", layers=1)
    with pytest.raises(ValueError, match="layers"):
        build_circuit("reupload", 4, 2, "D", layers=0)
    with pytest.raises(ValueError, match="re-uploads by design"):
        build_circuit("reupload", 4, 2, "D", reupload=True)

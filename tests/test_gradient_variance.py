"""The gradient-variance study: estimator, fit, McClean circuits, gradients and the CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.quantum import build_circuit
from qrl.quantum.circuit import Block, Gate, LayerStack
from qrl.studies.gradient_variance import (
    fit_log2_slope,
    gradient_function,
    run_study,
    sample_gradients,
    two_design_variance,
    variance_estimate,
)
from qrl.studies.mcclean import (
    INIT_ANGLE,
    literal_gates,
    mcclean_circuit,
    mcclean_params,
    sample_mcclean,
    theta_gradients,
)

from conftest import cirq_gate, cirq_reference, main_exit

cirq = pytest.importorskip("cirq")


def test_single_qubit_variance_is_analytic():
    # RY(a) then RX(b) on |0>: <Z> = cos a cos b, d<Z>/da = -sin a cos b, d<Z>/db = -cos a sin b.
    # With a, b ~ U(0, 2pi): Var = E[sin^2] E[cos^2] = 1/4, and Var of the squared gradient is
    # E[sin^4] E[cos^4] - 1/16 = 9/64 - 4/64, so the variance's standard error is sqrt(5/64/N).
    stack = LayerStack(1)
    stack.add("l", [(Block("b", (Gate("ry", (0,), 0), Gate("rx", (0,), 1)), 2), "input")])
    circuit = stack.build(((0,),), "one-qubit")
    n = 4000
    ab = np.random.default_rng(0).uniform(0, 2 * np.pi, (n, 2))
    grads = np.asarray(gradient_function(circuit)(jnp.asarray(ab, jnp.float32)))
    a, b = ab[:, 0], ab[:, 1]
    np.testing.assert_allclose(grads[:, 0], -np.sin(a) * np.cos(b), atol=1e-5)
    np.testing.assert_allclose(grads[:, 1], -np.cos(a) * np.sin(b), atol=1e-5)
    expected_se = np.sqrt(5 / 64 / n)
    for k in range(2):
        var, se = variance_estimate(grads[:, k:k + 1], n_boot=300)
        assert abs(var - 0.25) < 4 * expected_se
        assert 0.75 * expected_se < se < 1.33 * expected_se
    var_all, _ = variance_estimate(grads, n_boot=10)
    assert var_all == pytest.approx(np.mean(np.var(grads, axis=0, ddof=1)))


def test_fit_matches_polyfit_and_recovers_an_exact_slope():
    q = np.array([2, 4, 6, 8, 10])
    exact = fit_log2_slope(q, 3.0 * 2.0 ** (-0.7 * q), 0.1 * 3.0 * 2.0 ** (-0.7 * q))
    assert exact["slope"] == pytest.approx(-0.7)
    assert exact["chi2_red"] == pytest.approx(0.0, abs=1e-12)
    rng = np.random.default_rng(1)
    var = 2.0 ** (-q + rng.normal(0, 0.3, q.size))
    se = var * rng.uniform(0.05, 0.3, q.size)
    fit = fit_log2_slope(q, var, se)
    sigma = se / (var * np.log(2))
    (slope, _), cov = np.polyfit(q, np.log2(var), 1, w=1 / sigma, cov="unscaled")
    assert fit["slope"] == pytest.approx(slope)
    chi2 = fit["chi2_red"]
    assert chi2 > 1  # scatter 0.3 in log2 beats the stated errors, so the error is inflated
    assert fit["slope_se"] == pytest.approx(np.sqrt(cov[0, 0] * chi2))
    with pytest.raises(ValueError, match="distinct"):
        fit_log2_slope([4, 4], [0.1, 0.2], [0.01, 0.01])


def test_mcclean_circuit_structure():
    n, depth = 4, 3
    circuit = mcclean_circuit(n, depth)
    init, layers = circuit.layers
    assert init.repeats == 1 and [g.name for g in init.gates] == ["ry"] * n
    assert [g.qubits for g in init.gates] == [(q,) for q in range(n)]
    assert layers.repeats == depth
    rot = [g for g in layers.gates if g.name != "cz"]
    assert [(g.name, g.qubits) for g in rot] == [
        (name, (q,)) for q in range(n) for name in ("rx", "ry", "rz")]
    assert [g.qubits for g in layers.gates if g.name == "cz"] == [(q, q + 1) for q in range(n - 1)]
    assert circuit.readouts == ((0,),) and circuit.n_weights == 0
    axes, angles = sample_mcclean(jax.random.PRNGKey(0), 5, n, depth)
    params = np.asarray(mcclean_params(axes, angles))
    assert params.shape == (5, n + 3 * n * depth)
    np.testing.assert_allclose(params[:, :n], INIT_ANGLE)
    rot_params = params[:, n:].reshape(5, depth, n, 3)
    assert np.all((rot_params != 0).sum(-1) == 1)  # one rotation per qubit per layer
    assert set(np.unique(np.asarray(axes))) == {0, 1, 2}
    # the static circuit, identity gates dropped, is the literal random circuit
    bound = [g for g in circuit.bind(params[0], []) if g[2] is None or g[2] != 0.0]
    literal = literal_gates(np.asarray(axes[0]), np.asarray(angles[0]))
    assert [(a, b) for a, b, _ in bound] == [(a, b) for a, b, _ in literal]
    np.testing.assert_allclose([p or 0 for *_, p in bound], [p or 0 for *_, p in literal],
                               rtol=1e-6)


def cirq_z0(gates, n):
    qubits = cirq.LineQubit.range(n)
    ops = [cirq_gate(name, p).on(*[qubits[i] for i in qs]) for name, qs, p in gates]
    state = cirq.Simulator(dtype=np.complex128).simulate(
        cirq.Circuit(ops), qubit_order=qubits).final_state_vector
    return cirq.Z(qubits[0]).expectation_from_state_vector(
        state, {q: i for i, q in enumerate(qubits)}).real


def test_mcclean_theta_gradient_matches_cirq_finite_differences():
    n, depth = 3, 2
    axes, angles = sample_mcclean(jax.random.PRNGKey(3), 2, n, depth)
    grads = gradient_function(mcclean_circuit(n, depth))(mcclean_params(axes, angles))
    theta = np.asarray(theta_gradients(grads, axes))
    ax, an = np.asarray(axes[1]), np.asarray(angles[1], np.float64)
    eps = 1e-4
    for layer, q in [(0, 0), (1, 2)]:
        plus, minus = an.copy(), an.copy()
        plus[layer, q] += eps
        minus[layer, q] -= eps
        diff = cirq_z0(literal_gates(ax, plus), n) - cirq_z0(literal_gates(ax, minus), n)
        fd = diff / (2 * eps)
        assert theta[1, layer, q] == pytest.approx(fd, abs=2e-4)
    assert np.abs(theta).max() > 1e-2


@pytest.mark.parametrize("family,n", [("mcclean", 3), ("paper", 4), ("released", 4)])
def test_adjoint_agrees_with_parameter_shift(family, n):
    key = jax.random.PRNGKey(n)
    adj = sample_gradients(family, n, 3, key, depth=3, param="all")
    shift = sample_gradients(family, n, 3, key, depth=3, param="all", diff="parameter_shift")
    assert np.abs(adj).max() > 1e-2
    np.testing.assert_allclose(adj, shift, atol=2e-4)


def test_hybrid_first_weight_is_the_circuits_first_weight():
    # against central differences of Cirq's <Z_0> (readout 0 of the D output) in weight 0
    key = jax.random.PRNGKey(5)
    ours = sample_gradients("released", 4, 2, key, param="all")
    circuit = build_circuit("released", 4, 4, "D")
    assert ours.shape == (2, circuit.n_weights)
    params = np.asarray(jax.random.uniform(key, (2, circuit.n_params), jnp.float32, 0.0,
                                           2 * jnp.pi), np.float64)
    eps = 1e-4
    for s in range(2):
        x, w = params[s, :circuit.n_inputs], params[s, circuit.n_inputs:]
        step = np.zeros_like(w)
        step[0] = eps
        plus = cirq_reference(circuit, x, w + step)[1][0]
        minus = cirq_reference(circuit, x, w - step)[1][0]
        assert ours[s, 0] == pytest.approx((plus - minus) / (2 * eps), abs=1e-4)
    assert np.abs(ours[:, 0]).max() > 1e-2
    first = sample_gradients("released", 4, 2, key, param="first")
    np.testing.assert_allclose(first[:, 0], ours[:, 0], rtol=1e-6)


def test_deep_mcclean_reaches_the_two_design_limit():
    grads = sample_gradients("mcclean", 2, 2000, jax.random.PRNGKey(11), depth=30)
    var, se = variance_estimate(grads, n_boot=100)
    assert abs(var - float(two_design_variance(2))) < 4 * se
    assert float(two_design_variance(2)) == pytest.approx(4 / 45)  # d / (3 (d^2 - 1)), d = 4


@pytest.mark.slow  # CI time: a small study; the CLI's own run stays fast
def test_small_study_random_circuit_slope_is_negative():
    logs = []
    rows = run_study(["mcclean", "released"], [2, 3], 200, depth=20, progress=False,
                     log=logs.append, n_boot=50)
    assert [(r["family"], r["qubits"]) for r in rows] == [("mcclean", 2), ("mcclean", 3)]
    assert len(logs) == 1 and "released" in logs[0] and "[2, 3]" in logs[0]
    mc = [r for r in rows if r["family"] == "mcclean"]
    fit = fit_log2_slope([r["qubits"] for r in mc], [r["variance"] for r in mc],
                         [r["stderr"] for r in mc])
    assert fit["slope"] < 0
    assert all(r["stderr"] > 0 for r in rows)


@pytest.mark.parametrize("args,needle", [
    (["--samples", "0"], "samples"),
    (["--families", "mcclean", "nonsense"], "unknown family"),
    (["--param", "middle"], "unknown param"),
    (["--depth", "deep"], "--depth"),
    (["--depth", "0"], "depth"),
    (["--qubits", "40"], "qubit"),
    (["--qubits", "2", "3", "--families", "paper"], "4..16"),
])
def test_cli_bad_arguments_give_one_line_and_exit_2(capsys, tmp_path, args, needle):
    from experiments import gradient_variance

    out = tmp_path / "never-written"
    code, _, err = main_exit(capsys, gradient_variance, *args, "--out", out)
    assert code == 2
    assert len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_cli_small_run_writes_csv_json_png(tmp_path):
    from experiments.gradient_variance import main

    main(["--qubits", "2", "3", "--samples", "20", "--depth", "4", "--families", "mcclean",
          "paper", "--boot", "20", "--out", str(tmp_path), "--no-progress"])
    csv_lines = (tmp_path / "gradient_variance.csv").read_text().splitlines()
    assert csv_lines[0].startswith("family,qubits,variance,stderr")
    assert [line.split(",")[:2] for line in csv_lines[1:]] == [["mcclean", "2"], ["mcclean", "3"]]
    summary = json.loads((tmp_path / "gradient_variance.json").read_text())
    assert set(summary["fits"]) == {"mcclean"}  # paper exists from 4 qubits: skipped here
    assert summary["mcclean_depths"] == {"2": 4, "3": 4}
    assert (tmp_path / "gradient_variance.png").read_bytes()[:4] == b"\x89PNG"

"""Every gate equals cirq.unitary, global phase included."""

import cirq
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.quantum.circuit.gates import GATE_MATRICES, SHIFT_RULES, gate_matrix

from conftest import cirq_gate


@pytest.mark.parametrize("name", sorted(GATE_MATRICES))
@pytest.mark.parametrize("param", [0.0, 0.37, -1.3, 2.9])
def test_gate_matches_cirq(name, param):
    ours = np.asarray(gate_matrix(name, param, jnp.complex64))
    ref = cirq.unitary(cirq_gate(name, param))
    np.testing.assert_allclose(ours, ref, atol=2e-6)


@pytest.mark.parametrize("name", sorted(SHIFT_RULES))
def test_shift_rule_is_exact_for_one_gate(name):
    """d<psi|U^dag O U|psi>/dt from the two-term rule equals a central finite difference."""
    rng = np.random.default_rng(1)
    dim = 4 if name in ("xx", "yy", "zz") else 2
    psi = rng.normal(size=dim) + 1j * rng.normal(size=dim)
    psi /= np.linalg.norm(psi)
    obs = np.diag(rng.normal(size=dim))

    def f(t):
        u = cirq.unitary(cirq_gate(name, t))
        v = u @ psi
        return float(np.real(np.conj(v) @ obs @ v))

    s, c = SHIFT_RULES[name]
    t = 0.41
    eps = 1e-6
    assert np.isclose(c * (f(t + s) - f(t - s)), (f(t + eps) - f(t - eps)) / (2 * eps), atol=1e-6)


def test_unknown_gate():
    with pytest.raises(ValueError, match="unknown gate"):
        gate_matrix("swapp", 0.1)

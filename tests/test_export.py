"""Export to Cirq and OpenQASM: `python -m qrl.export` agrees with an independent simulation."""

import json
import subprocess
import sys

import cirq
import numpy as np
import pytest
from cirq.contrib.qasm_import import circuit_from_qasm

from qrl import export
from qrl.export import random_values
from qrl.models.variants import parse_variant
from qrl.quantum import build_circuit
from qrl.quantum.circuit.export import to_cirq
from qrl.quantum.compile import final_state

from conftest import main_exit


def cli(*args):
    return subprocess.run([sys.executable, "-m", "qrl.export", *args], capture_output=True,
                          text=True, timeout=600)


def qasm_readouts(text: str, n_qubits: int, readouts) -> np.ndarray:
    """Parse OpenQASM with Cirq's parser and simulate it in Cirq."""
    circuit = circuit_from_qasm(text)
    qubits = sorted(circuit.all_qubits(), key=lambda q: int(q.name.split("_")[-1]))
    assert len(qubits) == n_qubits
    state = cirq.Simulator(dtype=np.complex128).simulate(
        circuit, qubit_order=qubits).final_state_vector
    index = {q: i for i, q in enumerate(qubits)}
    return np.array([cirq.PauliString({qubits[q]: cirq.Z for q in r})
                     .expectation_from_state_vector(state, index).real for r in readouts])


@pytest.mark.parametrize("variant,arch,actions", [
    ("D5Q", "paper", 6), pytest.param("D10Q", "released", 4, marks=pytest.mark.slow),
    pytest.param("C5D", "paper", 6, marks=pytest.mark.slow),
    pytest.param("D5Q", "paper", 4, marks=pytest.mark.slow),
])
def test_cli_readouts_match_simulation_of_its_own_qasm(variant, arch, actions):
    qasm = cli("--variant", variant, "--arch", arch, "--actions", str(actions), "--seed", "3")
    assert qasm.returncode == 0, qasm.stderr
    assert qasm.stdout.startswith("OPENQASM 2.0;")
    out = cli("--variant", variant, "--arch", arch, "--actions", str(actions), "--seed", "3",
              "--expectations")
    ours = np.array(json.loads(out.stdout)["readouts"])
    v = parse_variant(variant)
    circuit = build_circuit(arch, v.qubits, actions, v.output)
    assert len(ours) == circuit.n_readouts
    ref = qasm_readouts(qasm.stdout, circuit.n_qubits, circuit.readouts)
    np.testing.assert_allclose(ours, ref, atol=1e-5)
    assert np.abs(ours).max() > 1e-3


def test_to_cirq_matches_statevector_with_phase():
    circuit = build_circuit("paper", 4, 4)
    inputs, weights = random_values(circuit, 1)
    ref = cirq.Simulator(dtype=np.complex128).simulate(
        to_cirq(circuit, inputs, weights), qubit_order=cirq.LineQubit.range(4)).final_state_vector
    np.testing.assert_allclose(np.asarray(final_state(circuit, inputs, weights)), ref, atol=5e-5)


@pytest.mark.parametrize("args,needle", [
    (("--variant", "Z5Q"), "unknown variant"),
    (("--variant", "D5Q", "--arch", "tfq"), "unknown arch"),
    (("--variant", "nature"), "classical"),
    (("--variant", "D4Q", "--actions", "9"), "2n-1"),
])
def test_cli_errors(capsys, args, needle):
    code, out, err = main_exit(capsys, export, *args)
    assert code == 2 and out == ""
    assert len(err) == 1 and needle in err[0], err

"""Export a circuit with bound values: to a `cirq.Circuit`, or to OpenQASM 2.0 text."""

from __future__ import annotations

import numpy as np

from qrl.quantum.circuit import Circuit

# qrl gate -> (OpenQASM gate, multiplier of the parameter); power gates P**t are R_P(pi t) up
# to a global phase, which no readout can see.
QASM_GATES = {
    "rx": ("rx", 1.0), "ry": ("ry", 1.0), "rz": ("rz", 1.0),
    "x": ("rx", np.pi), "y": ("ry", np.pi), "z": ("rz", np.pi),
    "xx": ("rxx", np.pi), "yy": ("ryy", np.pi), "zz": ("rzz", np.pi),
    "cnot": ("cx", None), "cz": ("cz", None),
}


def to_qasm(circuit: Circuit, inputs: np.ndarray, weights: np.ndarray) -> str:
    """OpenQASM 2.0 (qelib1 gates plus rxx/ryy/rzz), global phases dropped."""
    lines = [
        "OPENQASM 2.0;",
        'include "qelib1.inc";',
        f"// {circuit.name}: {circuit.n_inputs} inputs, {circuit.n_weights} weights bound;",
        "// readouts: " + ", ".join("Z" + "Z".join(str(q) for q in r) if len(r) == 1 else
                                    "*".join(f"Z{q}" for q in r) for r in circuit.readouts),
        f"qreg q[{circuit.n_qubits}];",
    ]
    for name, qubits, value in circuit.bind(inputs, weights):
        gate, mult = QASM_GATES[name]
        args = ",".join(f"q[{q}]" for q in qubits)
        if mult is None:
            lines.append(f"{gate} {args};")
        else:
            lines.append(f"{gate}({mult * value:.17g}) {args};")
    return "\n".join(lines) + "\n"


def to_cirq(circuit: Circuit, inputs: np.ndarray, weights: np.ndarray):
    """The same circuit as a `cirq.Circuit` on LineQubits 0..n-1 (exact gates, phases kept)."""
    try:
        import cirq
    except ImportError:
        raise ValueError("exporting to Cirq needs cirq-core: pip install cirq-core") from None
    qubits = cirq.LineQubit.range(circuit.n_qubits)
    make = {
        "rx": cirq.rx, "ry": cirq.ry, "rz": cirq.rz,
        "x": lambda t: cirq.XPowGate(exponent=t), "y": lambda t: cirq.YPowGate(exponent=t),
        "z": lambda t: cirq.ZPowGate(exponent=t), "xx": lambda t: cirq.XXPowGate(exponent=t),
        "yy": lambda t: cirq.YYPowGate(exponent=t), "zz": lambda t: cirq.ZZPowGate(exponent=t),
        "cnot": lambda _: cirq.CNOT, "cz": lambda _: cirq.CZ,
    }
    ops = [make[name](value).on(*(qubits[q] for q in qs))
           for name, qs, value in circuit.bind(inputs, weights)]
    return cirq.Circuit(ops)

"""Export the benchmark workload (paper circuit, bound gates per sample, qrl's readouts) as JSON.

    python -m benchmarks.workload --qubits 5 10 15 --batch 32 --out benchmarks/peers/work

Writes one `<n>q.json` per qubit count: {"n_qubits", "readouts", "gates": [[name, qubits]],
"values": [batch][gates] (null for constant gates), "expected": [batch][readouts]}.  The
values are those of `circuit.bind(inputs[b], weights)`: Cirq conventions (rotations in
radians, power gates as exponents).  Peers take every gate value as its own parameter.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from benchmarks._help import parser
from qrl.quantum import build_circuit, compile_circuit


def workload(n_qubits: int, batch: int, actions: int = 4, arch: str = "paper",
             seed: int = 0) -> dict:
    """The benchmark's circuit and values, with qrl's readouts for checking peers."""
    circuit = build_circuit(arch, n_qubits, actions, "Q")
    rng = np.random.default_rng(seed)
    inputs = rng.uniform(-np.pi, np.pi, (batch, circuit.n_inputs)).astype(np.float32)
    weights = rng.uniform(0, 2 * np.pi, circuit.n_weights).astype(np.float32)
    bound = [circuit.bind(inputs[b], weights) for b in range(batch)]
    expected = compile_circuit(circuit)(jnp.asarray(inputs), jnp.asarray(weights))
    return {
        "name": circuit.name, "n_qubits": n_qubits, "batch": batch,
        "readouts": [list(r) for r in circuit.readouts],
        "gates": [[name, list(qubits)] for name, qubits, _ in bound[0]],
        "values": [[v for _, _, v in row] for row in bound],
        "expected": np.asarray(expected, np.float64).tolist(),
    }


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--qubits", type=int, nargs="+", default=[5, 10, 15])
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--actions", type=int, default=4)
    p.add_argument("--out", type=Path, default=Path("benchmarks/peers/work"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for n in args.qubits:
        path = args.out / f"{n}q.json"
        path.write_text(json.dumps(workload(n, args.batch, args.actions)))
        print(path)


if __name__ == "__main__":
    main()

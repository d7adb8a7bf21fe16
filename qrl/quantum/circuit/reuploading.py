"""The re-uploading circuit of docs/model.md §8 (Freinberger et al. 2024; Skolik et al. 2022).

On n qubits with L layers: for l = 0..L-1, RX, RY, RZ(t[l, i, 0..2]) on every qubit i, a CZ
ring (CZ(i, i+1) for i < n-1, then CZ(0, n-1) unless n = 2) and RX(x[l, i]) on every qubit;
then a last variational layer t[L]. Inputs: x[l, i] is input number l*n + i; weights:
t[l, i, k] is weight number 3 (l n + i) + k, 3 n (L + 1) in all. Readout <Z_i> of every
qubit ("D": a Dense head follows) or of the first A qubits ("Q": one Q-value each).
"""

from __future__ import annotations

from qrl.quantum.circuit import Block, Circuit, Gate, LayerStack

REUPLOAD_QUBIT_RANGE = (2, 16)


def variational_layer(n: int) -> Block:
    """RX, RY, RZ on every qubit: qubit i's angles are local parameters 3i, 3i+1, 3i+2."""
    gates = tuple(Gate(name, (i,), 3 * i + k)
                  for i in range(n) for k, name in enumerate(("rx", "ry", "rz")))
    return Block("variational", gates, 3 * n)


def cz_ring(n: int) -> tuple[Gate, ...]:
    """CZ(i, i+1) for i < n-1, then the closing CZ(0, n-1) (left out for n = 2: a repeat)."""
    gates = [Gate("cz", (i, i + 1)) for i in range(n - 1)]
    if n > 2:
        gates.append(Gate("cz", (0, n - 1)))
    return tuple(gates)


def entangle_and_encode(n: int) -> Block:
    """The CZ ring, then RX(x[i]) on every qubit i (local parameter i)."""
    return Block("cz_ring+encoding", cz_ring(n) + tuple(Gate("rx", (i,), i) for i in range(n)),
                 n)


def reuploading_circuit(n_qubits: int, n_layers: int, n_actions: int,
                        output: str = "D") -> Circuit:
    """The circuit of model.md §8; `output` "D" reads <Z> of every qubit, "Q" of qubits 0..A-1."""
    lo, hi = REUPLOAD_QUBIT_RANGE
    if not lo <= n_qubits <= hi:
        raise ValueError(f"the re-uploading circuit takes {lo}..{hi} qubits, got {n_qubits}")
    if n_layers < 1:
        raise ValueError(f"--layers must be at least 1, got {n_layers}")
    if output not in ("D", "Q"):
        raise ValueError(f"unknown output {output!r}; valid: Q (quantum) or D (dense)")
    if output == "Q" and n_actions > n_qubits:
        raise ValueError(f"the re-uploading Q output reads one <Z> per action: {n_actions} "
                         f"actions need at least {n_actions} qubits, got {n_qubits}; use more "
                         "qubits or the D output")
    stack = LayerStack(n_qubits)
    stack.add("reupload", [(variational_layer(n_qubits), "weight"),
                           (entangle_and_encode(n_qubits), "input")], repeats=n_layers)
    stack.add("variational", [(variational_layer(n_qubits), "weight")])
    width = n_qubits if output == "D" else n_actions
    readouts = tuple((q,) for q in range(width))
    return stack.build(readouts, f"reupload-{n_qubits}q-{n_layers}l-{output}{n_actions}")

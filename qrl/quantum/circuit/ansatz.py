"""The paper's blocks (docs/model.md §2): HEA layer, two-qubit unitary, QCNN layer, pooling."""

from __future__ import annotations

from collections.abc import Sequence

from qrl.quantum.circuit import Block, Gate


def hea_layer(qubits: Sequence[int]) -> Block:
    """The paper's "Single Layer of Parameterized Circuit": 6m-6 angles on m qubits."""
    q = list(qubits)
    m = len(q)
    if m < 2:
        raise ValueError(f"an HEA layer needs at least 2 qubits, got {m}")
    gates: list[Gate] = []
    for k, name in enumerate(("rx", "ry", "rz")):
        gates += [Gate(name, (qb,), k * m + i) for i, qb in enumerate(q)]
    gates.append(Gate("cnot", (q[0], q[1])))
    if m > 2:
        gates.append(Gate("cnot", (q[m - 2], q[m - 1])))
    inner = q[1:m - 1]
    base = 3 * m
    for k, name in enumerate(("rx", "ry", "rz")):
        gates += [Gate(name, (qb,), base + k * len(inner) + i) for i, qb in enumerate(inner)]
    gates += [Gate("cnot", (q[i], q[i + 1])) for i in range(1, m - 2)]
    return Block("hea", tuple(gates), 3 * m + 3 * len(inner))


def two_qubit_unitary_gates(a: int, b: int, offset: int = 0) -> list[Gate]:
    """The paper's "Two Qubit Unitary": 15 power-gate exponents starting at `offset`."""
    p = offset
    return [
        Gate("x", (a,), p + 0), Gate("y", (a,), p + 1), Gate("z", (a,), p + 2),
        Gate("x", (b,), p + 3), Gate("y", (b,), p + 4), Gate("z", (b,), p + 5),
        Gate("zz", (a, b), p + 6), Gate("yy", (a, b), p + 7), Gate("xx", (a, b), p + 8),
        Gate("x", (a,), p + 9), Gate("y", (a,), p + 10), Gate("z", (a,), p + 11),
        Gate("x", (b,), p + 12), Gate("y", (b,), p + 13), Gate("z", (b,), p + 14),
    ]


def qcnn_pairs(qubits: Sequence[int]) -> list[tuple[int, int]]:
    """The QCNN layer's pairs: even-odd neighbours, then odd-even with wrap-around."""
    q = list(qubits)
    if len(q) < 2:
        raise ValueError(f"a QCNN layer needs at least 2 qubits, got {len(q)}")
    first = list(zip(q[0::2], q[1::2], strict=False))
    second = list(zip(q[1::2], q[2::2] + [q[0]], strict=False))
    return first + second


def qcnn_layer(qubits: Sequence[int], shared: bool = True) -> Block:
    """Two-qubit unitaries on every QCNN pair; one shared set of 15 exponents by default."""
    pairs = qcnn_pairs(qubits)
    gates: list[Gate] = []
    for i, (a, b) in enumerate(pairs):
        gates += two_qubit_unitary_gates(a, b, 0 if shared else 15 * i)
    return Block("qcnn", tuple(gates), 15 if shared else 15 * len(pairs))


def pool_layer(sources: Sequence[int], sinks: Sequence[int]) -> Block:
    """The paper's "Parameterized Quantum Pooling" on zip(sources, sinks), 6 shared exponents."""
    if len(sources) != len(sinks) or not sources:
        raise ValueError(f"pooling needs as many sources as sinks: {sources} -> {sinks}")
    gates: list[Gate] = []
    for src, snk in zip(sources, sinks, strict=True):
        gates += [Gate("x", (snk,), 0), Gate("y", (snk,), 1), Gate("z", (snk,), 2),
                  Gate("x", (src,), 3), Gate("y", (src,), 4), Gate("z", (src,), 5),
                  Gate("cnot", (src, snk)),
                  Gate("z", (snk,), 2, -1.0), Gate("y", (snk,), 1, -1.0),
                  Gate("x", (snk,), 0, -1.0)]
    return Block("pool", tuple(gates), 6)

"""TensorFlow Quantum (adjoint differentiator) on a qrl workload: check readouts, then time.

    benchmarks/peers/.venv-tfq/bin/python benchmarks/peers/tfq_bench.py WORK.json [...]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import cirq  # noqa: E402
import sympy  # noqa: E402
import tensorflow as tf  # noqa: E402
import tensorflow_quantum as tfq  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import as_exponents, check, emit, load, median_time  # noqa: E402

POWERS = {"rx": cirq.X, "ry": cirq.Y, "rz": cirq.Z, "x": cirq.X, "y": cirq.Y, "z": cirq.Z,
          "xx": cirq.XX, "yy": cirq.YY, "zz": cirq.ZZ}


def build(work: dict):
    """(circuit with one symbol per parametric gate, symbol names, readout operators)."""
    qubits = cirq.LineQubit.range(work["n_qubits"])
    ops, names = [], []
    for name, qs in work["gates"]:
        on = [qubits[q] for q in qs]
        if name == "cnot":
            ops.append(cirq.CNOT(*on))
        elif name == "cz":
            ops.append(cirq.CZ(*on))
        else:
            sym = sympy.Symbol(f"g{len(names)}")
            names.append(sym.name)
            ops.append((POWERS[name] ** sym).on(*on))
    readouts = [cirq.PauliString({qubits[q]: cirq.Z for q in r}) for r in work["readouts"]]
    return cirq.Circuit(ops), names, readouts


def bench(path: str, repeats: int) -> None:
    work = load(path)
    circuit, names, readouts = build(work)
    batch = work["batch"]
    layer = tfq.layers.Expectation(differentiator=tfq.differentiators.Adjoint())
    circuits = tfq.convert_to_tensor([circuit] * batch)
    values = tf.Variable(as_exponents(work), dtype=tf.float32)
    ops = tfq.convert_to_tensor([readouts] * batch)

    def forward():
        return layer(circuits, symbol_names=names, symbol_values=values, operators=ops)

    def grad():
        with tf.GradientTape() as tape:
            total = tf.reduce_sum(forward())
        return tape.gradient(total, values)

    t = time.perf_counter()
    out = forward().numpy()
    grad().numpy()
    compile_s = time.perf_counter() - t
    err = check(out, work["expected"], f"tfq {work['name']}")
    emit(peer="tfq-adjoint", qubits=work["n_qubits"], batch=batch, compile_s=round(compile_s, 3),
         forward_s=median_time(lambda: forward().numpy(), repeats),
         grad_s=median_time(lambda: grad().numpy(), repeats), max_readout_err=err,
         version=f"tensorflow-quantum {tfq.__version__}, tensorflow {tf.__version__}")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("work", nargs="+")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    for w in args.work:
        bench(w, args.repeats)

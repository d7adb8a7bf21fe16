"""PennyLane on a qrl workload: lightning.qubit (adjoint) and default.qubit (JAX, jit+vmap).

    benchmarks/peers/.venv-pl/bin/python benchmarks/peers/pennylane_bench.py WORK.json [...]

Cirq power gates P**t become rotations R_P(pi t) (they differ by a global phase only).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pennylane as qml

sys.path.insert(0, os.path.dirname(__file__))
from common import as_exponents, check, emit, load, median_time  # noqa: E402

jax.config.update("jax_platforms", "cpu")
jax.config.update("jax_enable_x64", True)
ROT = {"rx": qml.RX, "ry": qml.RY, "rz": qml.RZ, "x": qml.RX, "y": qml.RY, "z": qml.RZ,
       "xx": qml.IsingXX, "yy": qml.IsingYY, "zz": qml.IsingZZ}


def circuit_fn(work: dict):
    """The quantum function of one sample's exponents (one per parametric gate)."""
    gates, readouts = work["gates"], work["readouts"]

    def fn(exps):
        k = 0
        for name, qs in gates:
            if name == "cnot":
                qml.CNOT(wires=qs)
            elif name == "cz":
                qml.CZ(wires=qs)
            else:
                ROT[name](math.pi * exps[k], wires=qs)
                k += 1
        out = []
        for r in readouts:
            op = qml.PauliZ(r[0])
            for q in r[1:]:
                op = op @ qml.PauliZ(q)
            out.append(qml.expval(op))
        return out

    return fn


def bench_lightning(work: dict, values: np.ndarray, repeats: int) -> None:
    dev = qml.device("lightning.qubit", wires=work["n_qubits"])
    node = qml.QNode(circuit_fn(work), dev, diff_method="adjoint", interface="autograd")
    pnp = qml.numpy
    g = qml.grad(lambda v: qml.math.sum(qml.math.stack(node(v))))

    def forward():
        return [np.asarray(node(pnp.array(v, requires_grad=False))) for v in values]

    def grad():
        return [g(pnp.array(v, requires_grad=True)) for v in values]

    t = time.perf_counter()
    out = forward()
    grad()
    compile_s = time.perf_counter() - t
    err = check(out, work["expected"][:len(values)], f"lightning {work['name']}")
    scale = work["batch"] / len(values)  # a Python loop over samples: time scales with batch
    emit(peer="pennylane-lightning-adjoint", qubits=work["n_qubits"], batch=work["batch"],
         compile_s=round(compile_s, 3), forward_s=median_time(forward, repeats) * scale,
         grad_s=median_time(grad, repeats) * scale, max_readout_err=err,
         version=f"pennylane {qml.__version__}, autograd, loop over {len(values)} samples "
                 f"scaled to {work['batch']}")


def bench_default_jax(work: dict, values: np.ndarray, repeats: int) -> None:
    dev = qml.device("default.qubit", wires=work["n_qubits"])
    node = qml.QNode(circuit_fn(work), dev, diff_method="backprop", interface="jax")
    single = lambda v: jnp.stack(node(v))  # noqa: E731
    forward = jax.jit(jax.vmap(single))
    grad = jax.jit(jax.grad(lambda v: jax.vmap(single)(v).sum()))
    x = jnp.asarray(values, jnp.float64)
    t = time.perf_counter()
    out = np.asarray(forward(x))
    jax.block_until_ready(grad(x))
    compile_s = time.perf_counter() - t
    err = check(out, work["expected"], f"default.qubit {work['name']}")
    emit(peer="pennylane-default.qubit-jax", qubits=work["n_qubits"], batch=len(values),
         compile_s=round(compile_s, 3),
         forward_s=median_time(lambda: jax.block_until_ready(forward(x)), repeats),
         grad_s=median_time(lambda: jax.block_until_ready(grad(x)), repeats),
         max_readout_err=err, version=f"pennylane {qml.__version__}, jax {jax.__version__}, "
                                      "backprop, jit+vmap")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("work", nargs="+")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--devices", nargs="+", default=["lightning", "default"])
    p.add_argument("--lightning-samples", type=int, default=4,
                   help="time lightning on this many samples and scale to the batch")
    args = p.parse_args()
    for w in args.work:
        work = load(w)
        values = np.asarray(as_exponents(work), np.float64)
        if "lightning" in args.devices:
            bench_lightning(work, values[:args.lightning_samples], args.repeats)
        if "default" in args.devices:
            bench_default_jax(work, values, args.repeats)

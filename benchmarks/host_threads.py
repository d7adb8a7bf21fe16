"""The host engine on one thread against several, in one process: jitted forward and VJP.

    python -m benchmarks.host_threads --cases 15x32x1 10x32x1 10x32x5 5x32x25 --threads 1 2

A case is QUBITSxBATCHxPROBLEMS (problems > 1: vmapped, each with its own weights, as the
training loops call it). Prints one JSON line per case: the medians of --repeats calls per
thread count, and whether every thread count gave the first one's numbers bit for bit.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._help import parser
from benchmarks.simulator import median_time
from qrl.quantum import build_circuit
from qrl.quantum.engines.host.host import host_readouts


def case(n_qubits: int, batch: int, problems: int, threads: list[int], repeats: int) -> dict:
    """One case's forward and VJP per thread count, and whether their numbers agree."""
    circuit = build_circuit("paper", n_qubits, 4)
    rng = np.random.default_rng(n_qubits)
    x = jnp.asarray(rng.uniform(-np.pi, np.pi, (problems, batch, circuit.n_inputs)),
                    jnp.float32)
    w = jnp.asarray(rng.uniform(0, 2 * np.pi, (problems, circuit.n_weights)), jnp.float32)
    ct = jnp.asarray(rng.normal(size=(problems, batch, circuit.n_readouts)), jnp.float32)
    row = {"qubits": n_qubits, "batch": batch, "problems": problems, "fwd_ms": {},
           "grad_ms": {}, "bits_same": True}
    first = None
    for t in threads:
        f = jax.vmap(host_readouts(circuit, jnp.complex64, threads=t))
        fwd = jax.jit(f)
        grad = jax.jit(lambda a, b, c, f=f: jax.vjp(f, a, b)[1](c))
        got = [np.asarray(v) for v in (fwd(x, w), *grad(x, w, ct))]
        first = first or got
        row["bits_same"] &= all(np.array_equal(a, b) for a, b in zip(first, got, strict=True))
        row["fwd_ms"][str(t)] = round(median_time(fwd, (x, w), repeats) * 1e3, 2)
        row["grad_ms"][str(t)] = round(median_time(grad, (x, w, ct), repeats) * 1e3, 2)
    return row


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--cases", nargs="+", default=["15x32x1", "12x32x1", "10x32x1", "10x32x5",
                                                  "5x32x25"],
                   help="QUBITSxBATCHxPROBLEMS")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    for c in args.cases:
        try:
            n, b, problems = (int(v) for v in c.split("x"))
        except ValueError:
            p.error(f"--cases {c!r}: use QUBITSxBATCHxPROBLEMS, e.g. 10x32x5")
        print(json.dumps(case(n, b, problems, args.threads, args.repeats)), flush=True)


if __name__ == "__main__":
    main()

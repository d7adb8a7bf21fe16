"""Measure this machine's memory bandwidth and float32 matmul rate with JAX (for the model).

    python -m benchmarks.probe [--repeats 10]

Prints one JSON line: streaming GB/s, 2048x2048 matmul GFLOP/s, and a 64x64 block matmul
over a 15-qubit batch (the blocks engine's inner product).
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp

from benchmarks._help import parser
from benchmarks.simulator import median_time


def _best(fn, *args, repeats: int = 10) -> float:
    """Median time after one compiling call."""
    jax.block_until_ready(fn(*args))
    return median_time(fn, args, repeats)


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--repeats", type=int, default=10, help="timed calls per measurement (median)")
    repeats = p.parse_args(argv).repeats
    x = jnp.ones((2**25,), jnp.float32)  # 128 MiB: far beyond cache
    stream = _best(jax.jit(lambda v: v * 1.0001 + 0.5), x, repeats=repeats)
    bandwidth = 2 * x.nbytes / stream  # read + write
    a = jnp.ones((2048, 2048), jnp.float32)
    mm = _best(jax.jit(lambda m: m @ m), a, repeats=repeats)
    flops = 2 * 2048**3 / mm
    s = jnp.ones((64, 2**20 // 32), jnp.float32)  # a k=5 block on 15 qubits x 32 (real form)
    m = jnp.ones((64, 64), jnp.float32)
    blk = _best(jax.jit(lambda m, s: m @ s), m, s, repeats=repeats)
    print(json.dumps({"stream_GBps": round(bandwidth / 1e9, 2), "matmul_GFLOPs": round(
        flops / 1e9, 1), "block64_GFLOPs": round(2 * 64 * 64 * s.shape[1] / blk / 1e9, 1),
        "block64_GBps": round(2 * s.nbytes / blk / 1e9, 2)}))


if __name__ == "__main__":
    main()

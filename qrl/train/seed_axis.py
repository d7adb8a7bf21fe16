"""How a jitted update runs a run's seeds: batched (`vmap`), one after another in an XLA
loop (`map`, i.e. `lax.map`), or one after another unrolled (`unroll`).

`vmap` batches the seeds' work into larger ops: what GPUs, small circuits and dense
encoders want. On a CPU two cases run better seed by seed (ratios of the DDQN update,
batch 32, 5 seeds, measured side by side in one process on the 2-core CPU):
- circuits of 14+ qubits: five seeds' batches of 2^15-amplitude states spill the caches;
  `map` was 1.45x faster than `vmap` for D15Q (`unroll` 1.3x, with a longer compile);
- conv networks: XLA's CPU convolutions are slow when vmapped over seeds (a grouped
  convolution) and slower still inside a loop, so `unroll` was 1.55x faster than `vmap`
  for `classical` (`map` 4x slower) and 1.3x for C10Q.
`auto` applies these rules on a CPU and uses `vmap` elsewhere.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from qrl.models.variants import parse_variant

SEED_AXES = ("auto", "vmap", "map", "unroll")
MAP_FROM_QUBITS = 14
CONV_NETWORKS = ("classical", "nature", "minatar")


def resolve_seed_axis(mode: str, variant: str, qubits: int | None = None,
                      backend: str | None = None) -> str:
    """'vmap', 'map' or 'unroll' for a requested mode, a model variant (its qubit count
    overridden by `qubits`) and the JAX backend (default: the current one)."""
    if mode not in SEED_AXES:
        raise ValueError(f"unknown seed axis {mode!r}; valid: {', '.join(SEED_AXES)}")
    if mode != "auto":
        return mode
    if (backend or jax.default_backend()) != "cpu":
        return "vmap"
    v = parse_variant(variant)
    if v.hybrid and (qubits or v.qubits) >= MAP_FROM_QUBITS:
        return "map"
    if v.encoder == "conv" or v.name in CONV_NETWORKS:
        return "unroll"
    return "vmap"


def over_seeds(fn: Callable, mode: str) -> Callable:
    """`fn` on one seed's arguments -> a function over arguments with a leading seed axis."""
    if mode == "vmap":
        return jax.vmap(fn)
    if mode == "map":
        return lambda *args: jax.lax.map(lambda a: fn(*a), args)
    if mode == "unroll":
        def unrolled(*args):
            seeds = jax.tree.leaves(args)[0].shape[0]
            outs = [fn(*jax.tree.map(lambda x, k=k: x[k], args)) for k in range(seeds)]
            return jax.tree.map(lambda *xs: jnp.stack(xs), *outs)
        return unrolled
    raise ValueError(f"seed axis must be vmap, map or unroll here, got {mode!r}")

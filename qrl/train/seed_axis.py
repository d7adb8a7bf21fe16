"""How a jitted step runs a run's seeds: batched (`vmap`) or one after another (`lax.map`).

`vmap` batches the seeds' work into larger ops, which is what small circuits, classical
networks and GPUs want. On a CPU, 15-qubit seeds are better run one after another: five
seeds' batches of 2^15-amplitude states spill the caches, and `lax.map` made a 5-seed
D15Q update 1.45x faster (2 seeds: 1.1x), while it made D10Q's 1.1x slower. `auto` picks
`map` on a CPU for circuits of 14 qubits or more, `vmap` otherwise.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

from qrl.models.variants import parse_variant

SEED_AXES = ("auto", "vmap", "map")
MAP_FROM_QUBITS = 14


def resolve_seed_axis(mode: str, model_qubits: int | None, backend: str | None = None) -> str:
    """'vmap' or 'map' for a requested mode, the circuit's qubit count and the JAX backend."""
    if mode not in SEED_AXES:
        raise ValueError(f"unknown seed axis {mode!r}; valid: {', '.join(SEED_AXES)}")
    if mode != "auto":
        return mode
    backend = backend or jax.default_backend()
    big = model_qubits is not None and model_qubits >= MAP_FROM_QUBITS
    return "map" if backend == "cpu" and big else "vmap"


def model_qubits(model) -> int | None:
    """The circuit's qubit count of a ModelConfig (None for classical networks)."""
    variant = parse_variant(model.variant)
    return (model.qubits or variant.qubits) if variant.hybrid else None


def over_seeds(fn: Callable, mode: str) -> Callable:
    """`fn` on one seed's arguments -> a function over arguments with a leading seed axis."""
    if mode == "vmap":
        return jax.vmap(fn)
    if mode == "map":
        return lambda *args: jax.lax.map(lambda a: fn(*a), args)
    raise ValueError(f"seed axis must be 'vmap' or 'map' here, got {mode!r}")

"""The dense 2^n x 2^n unitary of a run of layers, built from moments in a few big ops.

The layers' fused 4x4 ops (fusion.py) are scheduled into moments, sets of ops on disjoint
qubits.  A moment's matrix is the Kronecker product of its ops (identity on idle qubits),
M[i, j] = prod_k op_k[sub_k(i), sub_k(j)] * [i and j agree on the idle qubits], which is
one gather from the stacked op entries with a static index table, for every moment at
once.  The moments are then multiplied by a tree of batched matmuls (log2 of their
count), so the traced program stays a few dozen operations however deep the run is.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from qrl.quantum.simulate import LayerPlan

HIGHEST = jax.lax.Precision.HIGHEST


def schedule(pairs: list[tuple[int, int]]) -> list[list[int]]:
    """Op indices per moment: each op in the first moment after the last one touching
    either of its qubits (ops on disjoint qubits commute, so the product is unchanged)."""
    moments: list[list[int]] = []
    busy: list[set[int]] = []
    last: dict[int, int] = {}
    for o, pair in enumerate(pairs):
        m = max((last[q] + 1 for q in pair if q in last), default=0)
        if m == len(moments):
            moments.append([])
            busy.append(set())
        moments[m].append(o)
        busy[m].update(pair)
        for q in pair:
            last[q] = m
    return moments


@dataclass(frozen=True, eq=False)
class MomentPlan:
    """Static tables turning the stacked op entries into every moment's 2^n x 2^n matrix."""

    n_qubits: int
    layers: tuple[LayerPlan, ...]
    table: np.ndarray  # [K, S, d, d] index into concat(op entries, [1, 0])
    n_entries: int     # 16 x number of ops

    @property
    def n_moments(self) -> int:
        return self.table.shape[0]


def make_moment_plan(layers: tuple[LayerPlan, ...], n_qubits: int) -> MomentPlan:
    """Schedule the unrolled ops of `layers` (repeats included) into moments."""
    pairs = [pair for lp in layers for _ in range(lp.slots.shape[0]) for pair in lp.fused.qubits]
    moments = schedule(pairs) or [[]]
    d = 2**n_qubits
    index = np.arange(d)
    bits = (index[:, None] >> (n_qubits - 1 - np.arange(n_qubits))[None]) & 1  # [d, n]
    one, zero = 16 * len(pairs), 16 * len(pairs) + 1
    width = max(len(m) for m in moments) + 1  # + the idle-qubit mask
    table = np.full((len(moments), width, d, d), one, dtype=np.int32)
    for k, ops in enumerate(moments):
        idle = np.ones(n_qubits, bool)
        for s, o in enumerate(ops):
            a, b = pairs[o]
            idle[[a, b]] = False
            row = 2 * bits[:, a] + bits[:, b]
            table[k, s] = 16 * o + 4 * row[:, None] + row[None, :]
        agree = (bits[:, None, idle] == bits[None, :, idle]).all(-1)
        table[k, -1] = np.where(agree, one, zero)
    return MomentPlan(n_qubits, layers, table, 16 * len(pairs))


def op_entries(plan: MomentPlan, flat: jnp.ndarray, dtype) -> jnp.ndarray:
    """Every op's 4x4 matrix, unrolled in application order, flattened, plus [1, 0]."""
    parts, start = [], 0
    for lp in plan.layers:
        r, p = lp.slots.shape
        angles = flat[start:start + r * p].reshape(r, p)
        start += r * p
        mats = jax.vmap(lambda a, lp=lp: lp.fused.op_matrices(a, dtype))(angles)
        parts.append(mats.reshape(-1))
    parts.append(jnp.asarray([1, 0], dtype))
    return jnp.concatenate(parts)


def tree_product(mats: jnp.ndarray) -> jnp.ndarray:
    """mats[K-1] @ ... @ mats[0] by pairwise batched matmuls."""
    while mats.shape[0] > 1:
        if mats.shape[0] % 2:
            mats = jnp.concatenate([mats, jnp.eye(mats.shape[1], dtype=mats.dtype)[None]])
        mats = jnp.matmul(mats[1::2], mats[0::2], precision=HIGHEST)
    return mats[0]


def moment_unitary(plan: MomentPlan, flat: jnp.ndarray, dtype) -> jnp.ndarray:
    """U [2^n, 2^n] of the layers from their flattened angles (layer by layer, repeat by
    repeat, as `heisenberg.flat_layer` orders them)."""
    entries = op_entries(plan, flat, dtype)
    moments = jnp.prod(entries[plan.table], axis=1)  # [K, d, d]
    return tree_product(moments)

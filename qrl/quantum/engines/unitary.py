"""The dense 2^n x 2^n unitary of a run of layers, built from moments in a few big ops.

The layers' fused 4x4 ops (fusion.py, built here with elementwise products) are scheduled
into moments, sets of ops on disjoint qubits.  A moment's matrix is the Kronecker product
of its ops (identity on idle qubits): each op's 4x4 is broadcast onto its qubits' row and
column axes of a (2,)*2n tensor and multiplied, one elementwise loop whose VJP is a few
reductions (a gather from a static index table was tried: its scatter-add VJP cost 2x).
The moments are multiplied by a tree of batched matmuls (log2 of their count).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from qrl.quantum.circuit.fusion import FusedLayer
from qrl.quantum.engines.qubitwise import mul2
from qrl.quantum.plan import LayerPlan
from qrl.quantum.precision import HIGHEST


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
    """The unrolled ops of a run of layers, scheduled into moments."""

    n_qubits: int
    layers: tuple[LayerPlan, ...]
    pairs: tuple[tuple[int, int], ...]  # each unrolled op's qubits (its 4x4 frame)
    moments: tuple[tuple[int, ...], ...]

    @property
    def n_moments(self) -> int:
        return len(self.moments)


def make_moment_plan(layers: tuple[LayerPlan, ...], n_qubits: int) -> MomentPlan:
    """Schedule the unrolled ops of `layers` (repeats included) into moments."""
    pairs = tuple(p for lp in layers for _ in range(lp.slots.shape[0]) for p in lp.fused.qubits)
    moments = tuple(tuple(m) for m in schedule(list(pairs))) or ((),)
    return MomentPlan(n_qubits, layers, pairs, moments)


def op_matrices(fused: FusedLayer, angles: jnp.ndarray, dtype) -> jnp.ndarray:
    """fusion.FusedLayer.op_matrices with elementwise 4x4 products (no tiny dots)."""
    sel = fused.member_matrices(angles, dtype)  # member 0 first
    while sel.shape[1] > 1:
        sel = mul2(sel[:, 1::2], sel[:, 0::2])
    return sel[:, 0]


def unrolled_ops(plan: MomentPlan, flat: jnp.ndarray, dtype) -> jnp.ndarray:
    """Every op's 4x4 matrix [n_ops, 4, 4], unrolled in application order."""
    parts, start = [], 0
    for lp in plan.layers:
        r, p = lp.slots.shape
        angles = flat[start:start + r * p].reshape(r, p)
        start += r * p
        mats = jax.vmap(lambda a, lp=lp: op_matrices(lp.fused, a, dtype))(angles)
        parts.append(mats.reshape(-1, 4, 4))
    return jnp.concatenate(parts) if parts else jnp.zeros((0, 4, 4), dtype)


def kron_moment(plan: MomentPlan, ops: jnp.ndarray, moment: tuple[int, ...],
                dtype) -> jnp.ndarray:
    """One moment's 2^n x 2^n matrix: its ops broadcast onto (row qubits, column qubits)
    axes and multiplied, identity on idle qubits (one fused elementwise loop)."""
    n = plan.n_qubits
    m = jnp.ones((1,) * (2 * n), dtype)
    idle = set(range(n))
    for o in moment:
        a, b = plan.pairs[o]
        idle -= {a, b}
        t = ops[o].reshape(2, 2, 2, 2)  # [row a, row b, col a, col b]
        if a > b:
            t, a, b = t.transpose(1, 0, 3, 2), b, a
        m = m * t.reshape([2 if ax in (a, b, n + a, n + b) else 1 for ax in range(2 * n)])
    for q in sorted(idle):
        eye = jnp.eye(2, dtype=dtype)
        m = m * eye.reshape([2 if ax in (q, n + q) else 1 for ax in range(2 * n)])
    return m.reshape(2**n, 2**n)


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
    ops = unrolled_ops(plan, flat, dtype)
    return tree_product(jnp.stack([kron_moment(plan, ops, m, dtype) for m in plan.moments]))

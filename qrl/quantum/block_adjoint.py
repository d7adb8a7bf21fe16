"""The adjoint method on blocked plans: one reverse sweep holding two real-form states."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from qrl.quantum.blocked import (
    BlockLayer,
    BlockPlan,
    apply_block,
    block_cotangent,
    block_expectations,
    real_form,
    run_blocks,
    scan_repeats,
)


def _layer_backward(bl: BlockLayer, psi, lam, angles, dtype, n: int):
    """Undo one repeat of a layer, returning the gradient of its angles."""
    mats = bl.block_matrices(angles, dtype)
    cotangents = [None] * len(mats)
    for b in reversed(range(len(mats))):
        qubits = bl.blocks[b].qubits
        m_dag = real_form(mats[b], dagger=True)
        psi = apply_block(psi, m_dag, qubits, n)
        cotangents[b] = block_cotangent(lam, psi, qubits, n)
        lam = apply_block(lam, m_dag, qubits, n)

    def overlap(a):
        return 2 * sum(jnp.real(jnp.sum(g * m))
                       for g, m in zip(cotangents, bl.block_matrices(a, dtype), strict=True))

    return psi, lam, jax.grad(overlap)(angles)


def block_adjoint_readouts(plan: BlockPlan, dtype) -> Callable:
    """angles (per layer) -> readouts, with the adjoint method as its custom VJP."""
    n = plan.n_qubits

    @jax.custom_vjp
    def readouts(angles):
        return block_expectations(plan, run_blocks(plan, angles, dtype))

    def fwd(angles):
        psi = run_blocks(plan, angles, dtype)
        return block_expectations(plan, psi), (angles, psi)

    def bwd(res, ct):
        angles, psi = res
        weights = jnp.asarray(plan.signs, ct.dtype) @ ct
        lam = psi * weights.astype(psi.dtype)[None]
        grads = []
        for bl, a in zip(reversed(plan.layers), reversed(angles), strict=True):
            def step(carry, ang, bl=bl):
                p, l_ = carry
                p, l_, g = _layer_backward(bl, p, l_, ang, dtype, n)
                return (p, l_), g
            (psi, lam), g = scan_repeats(step, (psi, lam), a, reverse=True)
            grads.append(g)
        return (tuple(reversed(grads)),)

    readouts.defvjp(fwd, bwd)
    return readouts

"""The adjoint method: one reverse sweep holding two statevectors (Jones & Gacon 2020)."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from qrl.quantum.simulate import (
    LayerPlan,
    Plan,
    apply_matrix,
    expectations,
    run_layers,
    scan_repeats,
)


def _op_cotangent(lam: jnp.ndarray, psi: jnp.ndarray, qubits: tuple[int, ...]) -> jnp.ndarray:
    """G[a, b] = sum over the other qubits of conj(lam)[a, ...] psi[b, ...]."""
    k = len(qubits)
    front = tuple(range(k))
    lam_m = jnp.moveaxis(lam, qubits, front).reshape(2**k, -1)
    psi_m = jnp.moveaxis(psi, qubits, front).reshape(2**k, -1)
    return jnp.conj(lam_m) @ psi_m.T


def _layer_backward(lp: LayerPlan, psi, lam, angles, dtype):
    """Undo one repeat of a layer, returning the gradient of its angles."""
    mats = lp.fused.op_matrices(angles, dtype)
    cotangents = []
    for o in reversed(range(lp.fused.n_ops)):
        qubits = lp.fused.qubits[o]
        u_dag = jnp.conj(mats[o]).T
        psi = apply_matrix(psi, u_dag, qubits)
        cotangents.append(_op_cotangent(lam, psi, qubits))
        lam = apply_matrix(lam, u_dag, qubits)
    g = jnp.stack(cotangents[::-1])

    def overlap(a):
        return 2 * jnp.real(jnp.sum(g * lp.fused.op_matrices(a, dtype)))

    return psi, lam, jax.grad(overlap)(angles)


def adjoint_readouts(plan: Plan, dtype) -> Callable:
    """angles (per layer) -> readouts, with the adjoint method as its custom VJP."""

    @jax.custom_vjp
    def readouts(angles):
        return expectations(plan, run_layers(plan, angles, dtype))

    def fwd(angles):
        psi = run_layers(plan, angles, dtype)
        return expectations(plan, psi), (angles, psi)

    def bwd(res, ct):
        angles, psi = res
        weights = jnp.asarray(plan.signs, ct.dtype) @ ct
        lam = psi * weights.reshape(psi.shape).astype(dtype)
        grads = []
        for lp, a in zip(reversed(plan.layers), reversed(angles), strict=True):
            def step(carry, ang, lp=lp):
                p, l_ = carry
                p, l_, g = _layer_backward(lp, p, l_, ang, dtype)
                return (p, l_), g
            (psi, lam), g = scan_repeats(step, (psi, lam), a, reverse=True)
            grads.append(g)
        return (tuple(reversed(grads)),)

    readouts.defvjp(fwd, bwd)
    return readouts

"""The adjoint method over a batch: one reverse sweep holding two statevectors per sample
(Jones & Gacon 2020), for any engine that supplies its `SweepOps`.

Layers reading only weights ("shared") have one set of matrices for the whole batch: their
cotangents are summed over the batch before the matrices' own VJP, which then runs once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from qrl.quantum.plan import scan_repeats
from qrl.quantum.precision import HIGHEST


class LayerOps(Protocol):
    """One layer's ops, as the adjoint sweep sees them (one sample's state)."""

    n_ops: int

    def matrices(self, angles: jnp.ndarray) -> Sequence[jnp.ndarray]:
        """Every op's complex matrix, in application order."""

    def undo(self, state: jnp.ndarray, matrix: jnp.ndarray, op: int) -> jnp.ndarray:
        """Apply the op's matrix's adjoint to a state."""

    def cotangent(self, lam: jnp.ndarray, psi: jnp.ndarray, op: int) -> jnp.ndarray:
        """G[a, b] = sum over the op's other qubits of conj(lam)[a, ...] psi[b, ...]."""


@dataclass(frozen=True, eq=False)
class SweepOps:
    """An engine's single-sample pieces: run, readouts, observable weighting, layers."""

    run: Callable[[tuple[jnp.ndarray, ...]], jnp.ndarray]   # angles -> final state
    expectations: Callable[[jnp.ndarray], jnp.ndarray]      # state -> readouts [R]
    weight: Callable[[jnp.ndarray, jnp.ndarray], jnp.ndarray]  # state * diag w [2^n]
    signs: np.ndarray  # [2^n, R]
    layers: tuple[Any, ...]  # LayerOps per layer


def _layer_backward(layer: LayerOps, psi, lam, angles, batched: bool):
    """Undo one repeat of a layer; the gradient of its angles (summed over a batch)."""
    mats, pullback = jax.vjp(layer.matrices, angles)

    def per_sample(fn):
        return jax.vmap(fn) if batched else fn

    cotangents = [None] * layer.n_ops
    for o in reversed(range(layer.n_ops)):
        undo = per_sample(lambda s, o=o: layer.undo(s, mats[o], o))
        psi = undo(psi)
        g = per_sample(lambda l_, p, o=o: layer.cotangent(l_, p, o))(lam, psi)
        cotangents[o] = g.sum(0) if batched else g
        lam = undo(lam)

    # d/d(angles) of 2 Re sum(G * M(angles)): the matrices' pullback of 2 G (JAX's
    # cotangents are not conjugated), reusing the matrices built above.
    if isinstance(mats, jax.Array):
        (grad,) = pullback(2 * jnp.stack(cotangents).astype(mats.dtype))
    else:
        (grad,) = pullback([2 * g.astype(m.dtype) for g, m in zip(cotangents, mats,
                                                                  strict=True)])
    return psi, lam, grad


def adjoint_readouts(ops: SweepOps, shared: tuple[bool, ...]) -> Callable:
    """Batched angles -> readouts [B, R], with the adjoint method as its custom VJP.

    angles: per layer [B, repeats, P], or [repeats, P] where `shared` (weights only).
    """
    axes = tuple(None if s else 0 for s in shared)
    run = jax.vmap(ops.run, in_axes=(axes,))
    expect = jax.vmap(ops.expectations)

    @jax.custom_vjp
    def readouts(angles):
        return expect(run(angles))

    def fwd(angles):
        psi = run(angles)
        return expect(psi), (angles, psi)

    def bwd(res, ct):
        angles, psi = res
        w = jnp.matmul(ct, jnp.asarray(ops.signs.T, ct.dtype), precision=HIGHEST)
        lam = jax.vmap(ops.weight)(psi, w)
        grads = []
        for layer, a, s in zip(reversed(ops.layers), reversed(angles), reversed(shared),
                               strict=True):
            if s:
                def step(carry, ang, layer=layer):
                    p, l_, g = _layer_backward(layer, *carry, ang, batched=True)
                    return (p, l_), g
                (psi, lam), g = scan_repeats(step, (psi, lam), a, reverse=True)
            else:
                def step(carry, ang, layer=layer):
                    one = jax.vmap(lambda p, l_, x: _layer_backward(layer, p, l_, x, False))
                    p, l_, g = one(*carry, ang)
                    return (p, l_), g
                (psi, lam), g = scan_repeats(step, (psi, lam), jnp.swapaxes(a, 0, 1),
                                             reverse=True)
                g = jnp.swapaxes(g, 0, 1)
            grads.append(g)
        return (tuple(reversed(grads)),)

    readouts.defvjp(fwd, bwd)
    return readouts

"""Every contraction of the traced simulator runs at HIGHEST precision (no TF32 on GPUs)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend import core as jcore

from qrl.quantum import build_circuit, compile_circuit
from qrl.quantum.engines.readouts import batched_readouts
from qrl.quantum.engines.registry import check

CONTRACTIONS = ("dot_general", "conv_general_dilated")
HIGHEST = jax.lax.Precision.HIGHEST


def sub_jaxprs(value):
    """The jaxprs inside one eqn parameter (scan/jit bodies, cond branches, custom rules)."""
    items = value if isinstance(value, list | tuple) else (value,)
    for item in items:
        if isinstance(item, jcore.ClosedJaxpr):
            yield item.jaxpr
        elif isinstance(item, jcore.Jaxpr):
            yield item


def contractions(jaxpr) -> list:
    """Every contraction eqn in a jaxpr and, recursively, in its sub-jaxprs."""
    found = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name in CONTRACTIONS:
            found.append(eqn)
        for value in eqn.params.values():
            for sub in sub_jaxprs(value):
                found += contractions(sub)
    return found


def is_highest(precision) -> bool:
    """Whether a dot's precision parameter pins both operands to HIGHEST."""
    if precision is None:
        return False
    items = precision if isinstance(precision, tuple) else (precision,)
    return all(p == HIGHEST for p in items)


def loose(fn, *args) -> tuple[int, list[str]]:
    """(contractions traced, descriptions of those without HIGHEST precision)."""
    eqns = contractions(jax.make_jaxpr(fn)(*args).jaxpr)
    bad = [f"{e.primitive.name} {[v.aval.str_short() for v in e.invars]} "
           f"precision={e.params.get('precision')}" for e in eqns
           if not is_highest(e.params.get("precision"))]
    return len(eqns), bad


def engines(circuit, diff):
    """(label, batched function) for each engine that `diff` runs on."""
    if diff == "parameter_shift":  # one engine (the per-op plan)
        return [("default", compile_circuit(circuit, diff))]
    out = [(m, batched_readouts(circuit, diff, jnp.complex64, True, m, 4))
           for m in ("pairs", "blocks")]
    if check("auto", circuit, jax.default_backend(), diff) == "host":
        return out  # numba's own float32 loops: no XLA contraction to set a precision on
    return out + [("default", compile_circuit(circuit, diff))]


def test_checker_flags_a_default_precision_dot():
    a = jnp.ones((3, 3))
    assert loose(lambda x: x @ x, a)[1]
    assert not loose(lambda x: jnp.matmul(x, x, precision=HIGHEST), a)[1]
    n, bad = loose(lambda x: jax.lax.scan(lambda c, _: (c @ c, None), x, None, 2)[0], a)
    assert n == 1 and bad  # found inside the scan's body


@pytest.mark.parametrize("arch", ["paper", "released"])
@pytest.mark.parametrize("diff", ["adjoint", "backprop", "parameter_shift"])
def test_simulator_contractions_are_highest(arch, diff):
    # 7 qubits with 4-qubit windows: window blocks and lone distant pairs both appear
    circuit = build_circuit(arch, 7, 4, "Q")
    rng = np.random.default_rng(0)
    inputs = jnp.asarray(rng.uniform(-1, 1, (2, circuit.n_inputs)), jnp.float32)
    weights = jnp.asarray(rng.uniform(-1, 1, circuit.n_weights), jnp.float32)
    for label, run in engines(circuit, diff):
        grad = jax.grad(lambda i, w, run=run: run(i, w).sum(), argnums=(0, 1))
        for what, fn in (("forward", run), ("gradient", grad)):
            n, bad = loose(fn, inputs, weights)
            assert n > 0, f"{label} {what}: no contraction traced"
            assert not bad, f"{arch} {diff} {label} {what}: {len(bad)} of {n} not HIGHEST: " \
                            f"{bad[:3]}"

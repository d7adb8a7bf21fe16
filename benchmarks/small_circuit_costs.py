"""Where a small circuit's time goes: batch-independent work (the suffix unitary U) against
per-sample work, and whether seeds vmapped together share anything.

    python -m benchmarks.small_circuit_costs --qubits 5 --actions 2 --seeds 1 5 25

Prints JSON lines: (1) a jitted no-op's dispatch time; (2) per seed count, U's construction
and construction + VJP vmapped over that many weight vectors (linear in seeds = compute, flat
= dispatch); (3) the engine's forward and gradient (diff="adjoint", method "auto") at one
seed and batch B for each --batch, whose slope splits per-sample from fixed cost.
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp

from benchmarks.simulator import machine, median_time
from qrl.quantum import build_circuit, compile_circuit
from qrl.quantum.engines.heisenberg import flat_layer, split_circuit, suffix_start
from qrl.quantum.engines.unitary import make_moment_plan, moment_unitary
from qrl.quantum.plan import layer_angle, make_plan


def unitary_costs(circuit, seeds: int, repeats: int) -> dict:
    """Median ms of building U (and U with its VJP) for `seeds` weight vectors at once."""
    _, suffix = split_circuit(circuit, suffix_start(circuit))
    plan = make_plan(suffix, True)
    moments = make_moment_plan(plan.layers, circuit.n_qubits)
    flat = flat_layer(plan.layers)

    def build(w):
        return moment_unitary(moments, layer_angle(flat, circuit.n_inputs, None, w)[0],
                              jnp.complex64)

    w = jax.random.uniform(jax.random.PRNGKey(1), (seeds, circuit.n_weights), minval=-1.0)
    d = 2 ** circuit.n_qubits
    weight = jnp.arange(d * d, dtype=jnp.float32).reshape(d, d)
    fwd = jax.jit(jax.vmap(build))
    grad = jax.jit(jax.grad(lambda w: (jnp.abs(jax.vmap(build)(w)) ** 2 * weight).sum()))
    return {"what": "U", "seeds": seeds, "moments": moments.n_moments,
            "build_ms": round(1e3 * median_time(fwd, (w,), repeats), 3),
            "build_vjp_ms": round(1e3 * median_time(grad, (w,), repeats), 3)}


def engine_costs(circuit, batch: int, repeats: int) -> dict:
    """Median ms of the compiled circuit's forward and gradient at one seed."""
    f = compile_circuit(circuit, "adjoint")
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    x = jax.random.uniform(keys[0], (batch, circuit.n_inputs), minval=-3.0, maxval=3.0)
    w = jax.random.uniform(keys[1], (circuit.n_weights,), minval=-1.0)
    ct = jax.random.normal(keys[2], (batch, circuit.n_readouts))
    grad = jax.jit(jax.grad(lambda x, w: (f(x, w) * ct).sum(), argnums=(0, 1)))
    return {"what": "engine", "batch": batch,
            "forward_ms": round(1e3 * median_time(f, (x, w), repeats), 3),
            "grad_ms": round(1e3 * median_time(grad, (x, w), repeats), 3)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--qubits", type=int, default=5)
    p.add_argument("--actions", type=int, default=2, help="2: CartPole's D5D circuit")
    p.add_argument("--output", default="D", choices=("D", "Q"))
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 5, 25])
    p.add_argument("--batch", type=int, nargs="+", default=[32, 160])
    p.add_argument("--repeats", type=int, default=100)
    args = p.parse_args(argv)
    circuit = build_circuit("paper", args.qubits, args.actions, args.output)
    if suffix_start(circuit) is None:
        raise SystemExit(f"{circuit.name} has no weight-only suffix (no U to time)")
    noop = jax.jit(lambda v: v + 1)
    print(json.dumps({"what": "dispatch", "ms": round(1e3 * median_time(
        noop, (jnp.zeros(4),), args.repeats), 3), "machine": machine()}), flush=True)
    for s in args.seeds:
        print(json.dumps(unitary_costs(circuit, s, args.repeats)), flush=True)
    for b in args.batch:
        print(json.dumps(engine_costs(circuit, b, args.repeats)), flush=True)


if __name__ == "__main__":
    main()

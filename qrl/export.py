"""Print a variant's circuit as OpenQASM 2.0, or qrl's readouts for it:

    python -m qrl.export --variant D5Q --arch paper --actions 4 --seed 0 [--expectations]

The circuit gets one random input (uniform in [-pi, pi]) and random weights (uniform in
[0, 2pi]) drawn from `--seed`.  `--expectations` prints `{"readouts": [...]}` instead: qrl's
simulated readouts (complex128) of exactly that circuit, in readout order.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from qrl.quantum.circuit.architectures import ARCHITECTURES, build_circuit
from qrl.quantum.circuit.export import to_qasm


def _fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        _fail(message)


def random_values(circuit, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The export's input and weights for `seed`."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, circuit.n_inputs),
            rng.uniform(0.0, 2 * np.pi, circuit.n_weights))


def main(argv: list[str] | None = None) -> None:
    from qrl.models.variants import parse_variant, valid_names

    p = _Parser(prog="python -m qrl.export", description=__doc__.splitlines()[0])
    p.add_argument("--variant", required=True)
    p.add_argument("--arch", default="paper")
    p.add_argument("--actions", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--symbol-order", default="circuit")
    p.add_argument("--expectations", action="store_true")
    args = p.parse_args(argv)
    try:
        variant = parse_variant(args.variant)
    except ValueError:
        _fail(f"unknown variant {args.variant!r}; valid: {valid_names()}")
    if not variant.hybrid:
        _fail(f"{args.variant!r} is classical and has no circuit; valid: {valid_names()}")
    if args.arch not in ARCHITECTURES:
        _fail(f"unknown arch {args.arch!r}; valid: {', '.join(ARCHITECTURES)}")
    try:
        circuit = build_circuit(args.arch, variant.qubits, args.actions, variant.output,
                                symbol_order=args.symbol_order)
    except ValueError as err:
        _fail(str(err))
    inputs, weights = random_values(circuit, args.seed)
    if not args.expectations:
        sys.stdout.write(to_qasm(circuit, inputs, weights))
        return
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from qrl.quantum.compile import compile_circuit

    run = compile_circuit(circuit, "backprop", jnp.complex128)
    readouts = run(jnp.asarray(inputs[None]), jnp.asarray(weights))[0]
    print(json.dumps({"readouts": [float(x) for x in np.asarray(readouts)]}))


if __name__ == "__main__":
    main()

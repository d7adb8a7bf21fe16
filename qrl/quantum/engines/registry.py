"""The engine table: one row per engine, saying what it supports and how it is built, and
`choose`, the one table of defaults that "auto" resolves through.

An engine is a way to simulate a Circuit and differentiate its readouts: one module (its
builder: circuit, diff, dtype, options -> batched readouts with their VJP) and one row
here. Each row declares the diff methods, JAX backends, qubit range and readouts (exact
or N-shot) its engine supports; `check` refuses any other combination with a ConfigError
(never silently ignored). Nothing outside this package branches on an engine's name: a
run resolves "auto" once (qrl.models.qnetwork.resolve_model) and passes the name on to
`build`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import jax

from qrl.errors import ConfigError
from qrl.quantum.circuit import Circuit
from qrl.quantum.engines import shots as shots_engine
from qrl.quantum.engines.blocks import BLOCKS_FROM_QUBITS, build_blocks
from qrl.quantum.engines.heisenberg import HEISENBERG_BELOW_QUBITS, build_heisenberg, suffix_start
from qrl.quantum.engines.host import build_host, host_available
from qrl.quantum.engines.options import EngineOptions
from qrl.quantum.engines.pairs import build_pairs

DIFF_METHODS = ("adjoint", "parameter_shift", "backprop")
BACKENDS = ("cpu", "gpu", "tpu")

Builder = Callable[[Circuit, str, object, EngineOptions], Callable]
"""(circuit, diff, dtype, options) -> (inputs[B, n_in], weights[n_w]) -> readouts[B, R]
(an N-shot engine's function takes a key third)."""


@dataclass(frozen=True)
class EngineSpec:
    """One engine: what it supports and its builder."""

    name: str
    build: Builder
    diffs: tuple[str, ...]
    backends: tuple[str, ...]
    min_qubits: int
    max_qubits: int
    shots: bool            # True: N-shot readouts only; False: exact readouts only
    needs_suffix: bool     # needs trailing weight-only layers after an input layer
    summary: str
    available: Callable[[], None] | None = None  # raises ConfigError where it cannot run
    reads: tuple[str, ...] = ()  # the EngineOptions fields it reads besides fuse


ENGINES: dict[str, EngineSpec] = {spec.name: spec for spec in (
    EngineSpec("heisenberg", build_heisenberg, ("adjoint", "backprop"), BACKENDS, 1, 16,
               False, True, "the weight-only suffix folded into one 2^n x 2^n unitary per "
               "batch (engines/heisenberg.py)", reads=("block_qubits",)),
    EngineSpec("blocks", build_blocks, ("adjoint", "backprop"), BACKENDS, 1, 20, False,
               False, "ops merged into one matrix per window of adjacent qubits "
               "(engines/blocks.py)", reads=("block_qubits",)),
    EngineSpec("pairs", build_pairs, DIFF_METHODS, BACKENDS, 1, 20, False, False,
               "each fused 4x4 op by a tensordot on its qubit pair (engines/pairs.py)"),
    EngineSpec("host", build_host, ("adjoint",), ("cpu",), 1, 20, False, False,
               "compiled numba loops called by XLA:CPU through FFI handlers "
               "(engines/host/)", available=host_available),
    EngineSpec("shots", shots_engine.build_shots, ("parameter_shift",), BACKENDS, 1, 20,
               True, False, "N-shot readouts, shift-rule gradients on fresh shots "
               "(engines/shots.py)", reads=("shots",)),
)}

ENGINE_NAMES = ("auto", *(name for name, spec in ENGINES.items() if not spec.shots))
"""The names a user types (--engine): the exact engines; an N-shot one is chosen by
--shots, not typed."""

HOST_UP_TO_QUBITS = 16
"""The CPU adjoint's crossover (benchmarks/README.md, "Crossovers"): with its vectorised
cotangents host has the fastest gradient in 16 of 18 rows at 11-16 qubits, 1 and 5 vmapped
seeds' minibatches, two passes at 14-16 (the others: one seed at 15 in a slow spell, 3.2
against 1.7 s, and 1.1 against 2.0 s in the other pass; five seeds at 14, 4.37 against
4.29 s, a tie); blocks above 16 (unmeasured)."""


def choose(circuit: Circuit, backend: str, diff: str, shots: bool = False,
           skip: frozenset[str] = frozenset()) -> str:
    """The engine "auto" runs: THE table of defaults, each row the measurement behind it
    (benchmarks/README.md); `skip`: engines that cannot run here (e.g. the host engine
    under an unknown XLA FFI)."""
    n = circuit.n_qubits
    if shots:  # the only engine that samples readouts
        return "shots"
    if diff == "parameter_shift":  # the only exact engine with the shift rule
        return "pairs"
    if ("host" not in skip and backend == "cpu" and diff == "adjoint"
            and n <= HOST_UP_TO_QUBITS):
        return "host"  # the CPU adjoint to 16 qubits: fastest measured (HOST_UP_TO_QUBITS)
    if n < HEISENBERG_BELOW_QUBITS and suffix_start(circuit):
        return "heisenberg"  # kept on GPU/TPU too: unmeasured there
    if n >= BLOCKS_FROM_QUBITS:
        return "blocks"  # from 8 qubits the windows' matrices pay for themselves
    return "pairs"


def _auto(circuit: Circuit, backend: str, diff: str, shots: bool) -> str:
    """choose's engine, passing over (with one warning each) engines that cannot run."""
    skip: frozenset[str] = frozenset()
    engine = choose(circuit, backend, diff, shots, skip)
    while ENGINES[engine].available is not None:
        try:
            ENGINES[engine].available()
            break
        except ConfigError as err:
            skip |= {engine}
            engine = choose(circuit, backend, diff, shots, skip)
            print(f"warning: {str(err).splitlines()[0]}; auto uses engine {engine!r} instead",
                  file=sys.stderr)
    return engine


def check(engine: str, circuit: Circuit, backend: str, diff: str, shots: bool = False) -> str:
    """The engine that will run ("auto" resolved), or a ConfigError saying what to change."""
    if diff not in DIFF_METHODS:
        raise ConfigError(f"unknown diff {diff!r}; valid: {', '.join(DIFF_METHODS)}")
    if engine == "auto":
        engine = _auto(circuit, backend, diff, shots)
    spec = ENGINES.get(engine)
    if spec is None:
        raise ConfigError(f"unknown engine {engine!r}; valid: {', '.join(ENGINE_NAMES)}")
    if shots and not spec.shots:
        raise ConfigError(f"--shots samples readouts with its own simulator: leave --engine "
                          f"at auto (engine {engine!r} computes exact readouts)")
    if spec.shots and not shots:
        raise ConfigError(f"engine {engine!r} samples readouts: give --shots N")
    if diff not in spec.diffs:
        hint = (" (shots estimate gradients by the parameter-shift rule)" if spec.shots
                else "; or --engine auto")
        raise ConfigError(f"engine {engine!r} does not compute diff {diff!r}: use --diff "
                          f"{' or '.join(spec.diffs)}{hint}")
    if backend not in spec.backends:
        raise ConfigError(f"engine {engine!r} runs on the {'/'.join(spec.backends)} backend "
                          f"only (this one is {backend!r}): use --engine auto")
    if not spec.min_qubits <= circuit.n_qubits <= spec.max_qubits:
        raise ConfigError(f"engine {engine!r} simulates {spec.min_qubits}-{spec.max_qubits} "
                          f"qubits, not {circuit.n_qubits}: use --engine auto")
    if spec.needs_suffix and suffix_start(circuit) is None:
        raise ConfigError(f"engine {engine!r}: {circuit.name} has no weight-only layers after "
                          "an input layer to fold into one unitary: use --engine auto")
    return engine


def build(engine: str, circuit: Circuit, diff: str, dtype,
          options: EngineOptions | None = None) -> Callable:
    """The engine's batched readouts for this backend (JAX's default), after `check`."""
    options = options or EngineOptions()
    name = check(engine, circuit, jax.default_backend(), diff, options.shots is not None)
    return ENGINES[name].build(circuit, diff, dtype, options)

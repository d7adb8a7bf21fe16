"""The engine table: what each circuit engine supports, and `choose`, the one table of
defaults that "auto" resolves through.

An engine is a way to simulate a Circuit and differentiate its readouts. Each declares the
diff methods, JAX backends, qubit range and readouts (exact or N-shot) it supports;
`check` refuses any other combination with a ConfigError (never silently ignored).
"""

from __future__ import annotations

from dataclasses import dataclass

from qrl.errors import ConfigError
from qrl.quantum.circuit import Circuit
from qrl.quantum.engines.heisenberg import suffix_start

DIFF_METHODS = ("adjoint", "parameter_shift", "backprop")
BACKENDS = ("cpu", "gpu", "tpu")


@dataclass(frozen=True)
class EngineSpec:
    """What one engine supports."""

    name: str
    diffs: tuple[str, ...]
    backends: tuple[str, ...]
    min_qubits: int
    max_qubits: int
    shots: bool            # True: N-shot readouts only; False: exact readouts only
    needs_suffix: bool     # needs trailing weight-only layers after an input layer
    summary: str


ENGINES: dict[str, EngineSpec] = {spec.name: spec for spec in (
    EngineSpec("pairs", DIFF_METHODS, BACKENDS, 1, 20, False, False,
               "each fused 4x4 op by a tensordot on its qubit pair (engines/pairs.py)"),
    EngineSpec("blocks", ("adjoint", "backprop"), BACKENDS, 1, 20, False, False,
               "ops merged into one matrix per window of adjacent qubits (engines/blocks.py)"),
    EngineSpec("heisenberg", ("adjoint", "backprop"), BACKENDS, 1, 16, False, True,
               "the weight-only suffix folded into one 2^n x 2^n unitary per batch "
               "(engines/heisenberg.py)"),
    EngineSpec("host", ("adjoint",), ("cpu",), 1, 20, False, False,
               "compiled numba loops called by XLA:CPU through FFI handlers (engines/host.py)"),
    EngineSpec("shots", ("parameter_shift",), BACKENDS, 1, 20, True, False,
               "N-shot readouts, shift-rule gradients on fresh shots (gradients/shots.py)"),
)}

ENGINE_NAMES = ("auto", "heisenberg", "blocks", "pairs", "host")
"""The names a user types (--engine); "shots" is chosen by --shots, not typed."""

HOST_UP_TO_QUBITS = 5
BLOCKS_FROM_QUBITS = 8
HEISENBERG_BELOW_QUBITS = 7


def choose(circuit: Circuit, backend: str, diff: str, shots: bool = False,
           host: bool = True) -> str:
    """The engine "auto" runs: THE table of defaults, each row the measurement behind it
    (`host=False`: the choice where the host engine cannot run, e.g. an unknown XLA FFI)."""
    n = circuit.n_qubits
    if shots:  # the only engine that samples readouts
        return "shots"
    if diff == "parameter_shift":  # the only exact engine with the shift rule
        return "pairs"
    if host and backend == "cpu" and diff == "adjoint" and n <= HOST_UP_TO_QUBITS:
        # 2-core CPU, 5 qubits: CartPole D5D 5 seeds x 100k 95 s vs ~499 s with the old
        # auto (heisenberg); 5 seeds x 32 gradient 4.2 ms vs 11.4 ms heisenberg; MinAtar C5Q
        # / classical 1.41x side by side (README Performance, benchmarks/README.md).
        # Above 5 qubits unmeasured: the rows below keep their choice.
        return "host"
    if n < HEISENBERG_BELOW_QUBITS and suffix_start(circuit):
        # 2-core CPU gradient: 6 qubits 5.0 ms vs 7.1 ms pairs, 7 qubits 21.7 vs 17.4 ms;
        # kept on GPU/TPU too: unmeasured there, dense d x d products suit them
        return "heisenberg"
    if n >= BLOCKS_FROM_QUBITS:
        # from 8 qubits the windows' matrices pay for themselves (below, building them
        # dominates): benchmarks/simulator.py, README Performance
        return "blocks"
    return "pairs"


def check(engine: str, circuit: Circuit, backend: str, diff: str, shots: bool = False) -> str:
    """The engine that will run (auto resolved), or a ConfigError saying what to change."""
    if diff not in DIFF_METHODS:
        raise ConfigError(f"unknown diff {diff!r}; valid: {', '.join(DIFF_METHODS)}")
    if engine == "auto":
        engine = choose(circuit, backend, diff, shots)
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

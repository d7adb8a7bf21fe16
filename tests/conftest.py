"""Shared test helpers: a CLI run in-process as `python -m` runs it, and an independent Cirq
translation of qrl circuits."""

from __future__ import annotations

import inspect
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest

_CACHE_ENV = "JAX_COMPILATION_CACHE_DIR"


def pytest_configure(config):
    """One XLA compilation cache for the whole test run, shared by the xdist workers.

    Many tests compile the same program again (a run and its resume, the CLI subprocesses,
    one model under several checks); the cache turns those compiles into file reads. It is
    keyed on the program, the flags and the jax version, so it cannot change a result. The
    controller makes it before it starts the workers (they inherit the variable) and
    removes it at the end; a directory the caller set is used as it is and kept. jax reads
    these variables when it is imported, which is after this hook (collection).
    """
    if hasattr(config, "workerinput") or os.environ.get(_CACHE_ENV):
        return
    path = tempfile.mkdtemp(prefix="qrl-test-xla-cache-")
    config._qrl_xla_cache = path
    os.environ[_CACHE_ENV] = path
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")  # default 1 s
    _fast_compiles()
    if os.environ.get(_WARM_ENV) and config.getoption("numprocesses", None):
        _warm_host_engine()


_WARM_ENV = "QRL_TEST_WARM_HOST"  # set by `make test`
_OPT_FLAG = "--xla_backend_optimization_level"


def _fast_compiles() -> None:
    """XLA's CPU backend at LLVM optimisation level 0 for the test run (workers and the CLI
    subprocesses inherit it), unless XLA_FLAGS already names a level or QRL_TEST_XLA_OPT=1.

    The tests compile many small programs and run each briefly, so LLVM's optimisation
    passes are most of their time: on this 2-core box level 0 took the PPO and layer-rate
    tests from 160 s to 91-104 s (level 1: 139 s of 182). The level changes machine code
    only, not the HLO that XLA's own passes produce, and XLA:CPU runs without fast-math
    either way, so every comparison keeps its reference and tolerance (a run and its
    resume, or two code paths, are compiled the same way). One exception, said where it
    is: a value XLA computes in two fusions may round differently in each at level 0
    (test_loops' target copy). Training and benchmarks run at XLA's default;
    `QRL_TEST_XLA_OPT=1 make test` runs the tests there too.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("QRL_TEST_XLA_OPT") == "1" or _OPT_FLAG in flags:
        return
    os.environ["XLA_FLAGS"] = f"{flags} {_OPT_FLAG}=0".strip()


def _warm_host_engine() -> None:
    """Compile the host engine's numba handlers (both precisions, in parallel) before the
    xdist workers start, so that they load numba's cache instead of each compiling the same
    handlers at once (minutes per precision on a fresh 2-core clone). A failure here is left
    to the tests that use the engine to report."""
    code = ("import numpy as np; from qrl.quantum.engines.host.host import _compiled; "
            "_compiled(np.{})")
    procs = [subprocess.Popen([sys.executable, "-c", code.format(real)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for real in ("float32", "float64")]
    for proc in procs:
        proc.wait()


def pytest_unconfigure(config):
    path = getattr(config, "_qrl_xla_cache", None)
    if path:
        shutil.rmtree(path, ignore_errors=True)


def main_exit(capsys, module, *argv) -> tuple[int, str, list[str]]:
    """(exit status, stdout, stderr lines) of `python -m <module> *argv`, run in-process:
    `module.main(argv)` called as the module's `if __name__ == "__main__":` block calls it
    (`guarded(main)` or a bare `main()`), without a new interpreter importing jax (seconds a
    call). An exception the entry point lets through (a traceback) fails the test."""
    from experiments._cli import guarded  # not at the top: jax is imported after configure

    entry = inspect.getsource(module).rsplit('if __name__ == "__main__":', 1)[-1].strip()

    def call():
        return module.main([str(a) for a in argv])

    def bare():
        call()
        raise SystemExit(0)  # the module's end

    runs = {"guarded(main)": lambda: guarded(call), "main()": bare}
    assert entry in runs, f"{module.__name__}'s __main__ runs {entry[:60]!r}: teach main_exit"
    with pytest.raises(SystemExit) as exit_:
        runs[entry]()
    captured = capsys.readouterr()
    return exit_.value.code, captured.out, captured.err.splitlines()


cirq = pytest.importorskip("cirq")


def cirq_gate(name: str, param: float | None):
    """The Cirq gate for a qrl gate name and its numeric parameter."""
    return {
        "rx": lambda t: cirq.rx(t), "ry": lambda t: cirq.ry(t), "rz": lambda t: cirq.rz(t),
        "x": lambda t: cirq.XPowGate(exponent=t), "y": lambda t: cirq.YPowGate(exponent=t),
        "z": lambda t: cirq.ZPowGate(exponent=t),
        "xx": lambda t: cirq.XXPowGate(exponent=t), "yy": lambda t: cirq.YYPowGate(exponent=t),
        "zz": lambda t: cirq.ZZPowGate(exponent=t), "cnot": lambda t: cirq.CNOT,
        "cz": lambda t: cirq.CZ,
    }[name](param)


def cirq_reference(circuit, inputs, weights):
    """(final state, readouts) of a qrl circuit simulated gate by gate in Cirq."""
    qubits = cirq.LineQubit.range(circuit.n_qubits)
    ops = [cirq_gate(name, p).on(*[qubits[i] for i in qs])
           for name, qs, p in circuit.bind(inputs, weights)]
    result = cirq.Simulator(dtype=np.complex128).simulate(cirq.Circuit(ops), qubit_order=qubits)
    state = result.final_state_vector
    readouts = []
    for zs in circuit.readouts:
        obs = cirq.PauliString({qubits[q]: cirq.Z for q in zs})
        readouts.append(obs.expectation_from_state_vector(
            state, {q: i for i, q in enumerate(qubits)}).real)
    return state, np.asarray(readouts)

"""The engine registry: the defaults choose() picks, and every unsupported combination refused
with a ConfigError when the model is configured (never silently ignored)."""

import dataclasses

import pytest

from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, resolve_model
from qrl.quantum import build_circuit
from qrl.quantum.circuit import LayerStack
from qrl.quantum.circuit.ansatz import hea_layer
from qrl.quantum.engines.registry import ENGINE_NAMES, ENGINES, check, choose


def test_auto_is_host_on_the_cpu_for_the_measured_circuits_and_not_elsewhere():
    d5d = build_circuit("paper", 5, 2, "D")   # CartPole D5D
    c5q = build_circuit("paper", 5, 3, "Q")   # MinAtar C5Q (Breakout's 3 actions)
    for circuit in (d5d, c5q):
        assert choose(circuit, "cpu", "adjoint") == "host"
        assert choose(circuit, "gpu", "adjoint") == "heisenberg"
        assert choose(circuit, "tpu", "adjoint") == "heisenberg"
        assert choose(circuit, "cpu", "backprop") == "heisenberg"   # host: adjoint only
        assert choose(circuit, "cpu", "parameter_shift") == "pairs"
        assert choose(circuit, "cpu", "adjoint", shots=True) == "shots"
    # to 16 qubits the CPU adjoint is host's (the crossovers), above blocks'; without the
    # host engine (its FFI refused) the statevector rows below it keep theirs
    no_host = frozenset({"host"})
    for n, fallback in ((6, "heisenberg"), (7, "pairs"), (10, "blocks"), (15, "blocks"),
                        (16, "blocks")):
        circuit = build_circuit("paper", n, 4, "Q")
        assert choose(circuit, "cpu", "adjoint") == "host", n
        assert choose(circuit, "cpu", "adjoint", skip=no_host) == fallback, n
        assert choose(circuit, "gpu", "adjoint") == fallback, n
    # (every built-in architecture stops at 16 qubits, so blocks' CPU row above it is kept
    # for circuits built by hand)


def test_resolve_model_records_what_runs():
    cpu = resolve_model(ModelConfig(variant="D5D"), "cpu")
    assert (cpu.engine, cpu.conv) == ("host", "patches")
    gpu = resolve_model(ModelConfig(variant="C5Q"), "gpu")
    assert (gpu.engine, gpu.conv) == ("heisenberg", "xla")
    kept = resolve_model(ModelConfig(variant="C5Q", engine="pairs", conv="xla"), "cpu")
    assert (kept.engine, kept.conv) == ("pairs", "xla")
    assert resolve_model(cpu, "cpu") == cpu   # a resumed run keeps what it recorded
    shots = resolve_model(ModelConfig(variant="D5D", shots=100, diff="parameter_shift"), "cpu")
    assert shots.engine == "shots"


@pytest.mark.parametrize("fields, backend, words", [
    ({"engine": "host", "diff": "parameter_shift"}, "cpu", "does not compute diff"),
    ({"engine": "host", "diff": "backprop"}, "cpu", "does not compute diff"),
    ({"engine": "host"}, "gpu", "cpu backend only"),
    ({"engine": "blocks", "diff": "parameter_shift"}, "cpu", "does not compute diff"),
    ({"engine": "heisenberg", "diff": "parameter_shift"}, "cpu", "does not compute diff"),
    ({"engine": "pairs", "shots": 100, "diff": "parameter_shift"}, "cpu", "--shots"),
    ({"engine": "host", "shots": 100}, "cpu", "--shots"),
    ({"shots": 100}, "cpu", "does not compute diff 'adjoint'"),     # shots: shift rule only
    ({"shots": 100, "diff": "backprop"}, "cpu", "does not compute diff 'backprop'"),
    ({"engine": "shots"}, "cpu", "give --shots"),
    ({"engine": "turbo"}, "cpu", "unknown engine"),
    ({"diff": "finite"}, "cpu", "unknown diff"),
])
def test_unsupported_combinations_are_config_errors(fields, backend, words):
    with pytest.raises(ConfigError, match=words):
        resolve_model(ModelConfig(variant="D5D", **fields), backend)


def test_heisenberg_needs_a_suffix_and_engines_keep_to_their_qubit_range():
    enc = LayerStack(5)
    enc.add("enc", [(hea_layer(range(5)), "input")])
    no_suffix = enc.build(((0,),), "enc")
    with pytest.raises(ConfigError, match="no weight-only layers"):
        check("heisenberg", no_suffix, "cpu", "adjoint")
    assert check("auto", no_suffix, "gpu", "adjoint") == "pairs"
    big = build_circuit("paper", 16, 4, "Q")
    assert ENGINES["heisenberg"].max_qubits < 17 <= ENGINES["pairs"].max_qubits + 1
    assert check("pairs", big, "cpu", "adjoint") == "pairs"


def test_the_typed_names_are_the_tables_exact_engines():
    assert ENGINE_NAMES == ("auto", "heisenberg", "blocks", "pairs", "host")
    from experiments import atari, cartpole, minatar

    for cli in (cartpole, minatar, atari):
        choices = cli.parser()._option_string_actions["--engine"].choices
        assert tuple(choices) == ENGINE_NAMES


def test_build_runs_the_rows_builder(monkeypatch):
    """build() calls the resolved row's builder with the circuit, diff, dtype and options:
    no if-chain on the name."""
    import jax.numpy as jnp

    from qrl.quantum.engines.options import EngineOptions
    from qrl.quantum.engines.registry import build

    seen = []
    for name in ("pairs", "blocks"):
        monkeypatch.setitem(ENGINES, name, dataclasses.replace(
            ENGINES[name], build=lambda *a, name=name: seen.append((name, *a)) or name))
    circuit = build_circuit("paper", 8, 4, "Q")
    options = EngineOptions(block_qubits=3)
    assert build("pairs", circuit, "backprop", jnp.complex64, options) == "pairs"
    assert build("auto", circuit, "backprop", jnp.complex64, options) == "blocks"  # 8 qubits
    assert seen[0] == ("pairs", circuit, "backprop", jnp.complex64, options)


def test_auto_falls_back_from_host_when_the_ffi_is_refused(monkeypatch, capsys):
    """A jax whose XLA FFI the host engine cannot read: auto warns once and picks the next
    row of the table; an explicit --engine host still refuses at build time; a model built
    with the resolved name warns no more."""
    from qrl.quantum.engines.host import host_ffi

    def refuse() -> str:
        raise ConfigError("the XLA FFI API is 0.9, the host engine reads 0.1-0.3")

    monkeypatch.setattr(host_ffi, "check_ffi", refuse)
    model = resolve_model(ModelConfig(variant="D5D"), "cpu")
    assert model.engine == "heisenberg"
    err = capsys.readouterr().err
    assert err.count("auto uses engine 'heisenberg' instead") == 1
    assert resolve_model(model, "cpu") == model and capsys.readouterr().err == ""
    assert resolve_model(ModelConfig(variant="D5D", engine="host"), "cpu").engine == "host"

"""The hybrid Q-networks (issue 3): shapes, gradients, parameter counts and the options.

Shapes and counts use `jax.eval_shape` (tracing only); real forwards compile a few models,
the exhaustive ones are marked slow.  Regenerate docs/parameter_counts.md with
`python tests/test_models.py`.
"""

from __future__ import annotations

import functools
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.models.hybrid import HybridQNetwork
from qrl.models.qnetwork import ModelConfig, QNetwork, make_q_network
from qrl.models.variants import PAPER_VARIANTS, parse_variant
from qrl.quantum import build_circuit, compile_circuit
from qrl.quantum.circuit import LayerStack
from qrl.quantum.circuit.ansatz import hea_layer
from qrl.quantum.circuit.architectures import tfq_sorted_permutation

from conftest import cirq_reference

ATARI = (84, 84, 4)
VECTOR = (4,)
GAMES = {"breakout": 4, "pong": 6}
ARCHS = ("paper", "released")
CLASSICAL = ("classical", "nature", "classical-small")
DIFFS = ("adjoint", "parameter_shift", "backprop")
DOC = Path(__file__).resolve().parents[1] / "docs" / "parameter_counts.md"
# LLVM's -O0: these tests run each compiled function once or twice, so compiling fast wins
# (at -O2 the CPU compile of a 4-D conv kernel's random init alone takes seconds)
jit = functools.partial(jax.jit, compiler_options={"xla_backend_optimization_level": 0})


def frames(batch: int = 2, seed: int = 0) -> jnp.ndarray:
    """Random uint8 Atari frame stacks [batch, 84, 84, 4]."""
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.integers(0, 256, (batch, *ATARI), dtype=np.uint8))


def vectors(batch: int = 3, seed: int = 0) -> jnp.ndarray:
    """Random float32 observations [batch, 4] (the vector encoder's input)."""
    return jnp.asarray(np.random.default_rng(seed).normal(size=(batch, *VECTOR)), jnp.float32)


def net_for(variant: str, arch: str = "paper", actions: int = 4, obs_shape=ATARI,
            **options) -> QNetwork:
    """make_q_network for a variant, architecture, action count and observation shape."""
    return make_q_network(ModelConfig(variant=variant, arch=arch, **options), obs_shape, actions)


@functools.cache
def traced(variant: str, arch: str, actions: int) -> tuple[tuple[int, ...], dict, QNetwork]:
    """(Q shape, param counts, net) for a batch of 3 Atari frames, by eval_shape only."""
    net = net_for(variant, arch, actions)
    obs = jax.ShapeDtypeStruct((3, *ATARI), jnp.uint8)
    q, params = jax.eval_shape(net.module.init_with_output, jax.random.PRNGKey(0), obs)
    return q.shape, net.param_counts(params), net


def initialised(net: QNetwork, obs: jnp.ndarray, seed: int = 0):
    """(q, params) from one compiled init_with_output (a real forward with the real init)."""
    return jit(net.module.init_with_output)(jax.random.PRNGKey(seed), obs)


def expected_q_values(variant: str, arch: str, actions: int) -> int:
    """Q-values the agent chooses among: A, except the released Q output's min(A, 5 or 6)."""
    v = parse_variant(variant)
    if arch == "released" and v.output == "Q":
        return min(actions, 6 if v.qubits == 15 else 5)
    return actions


# ---------------------------------------------------------------------------- 1. shapes


@pytest.mark.parametrize("arch", ARCHS)
@pytest.mark.parametrize("game", GAMES)
def test_every_variant_gives_q_values_of_the_right_shape(arch, game):
    actions = GAMES[game]
    for variant in PAPER_VARIANTS:
        shape, _, net = traced(variant, arch, actions)
        want = expected_q_values(variant, arch, actions)
        assert net.n_actions == want, variant
        assert net.env_actions == actions
        assert shape == (3, want), variant
        assert net.circuit.n_qubits == parse_variant(variant).qubits


def test_released_q_output_reads_min_a_5_or_6_qubits():
    for n, pong_q in ((5, 5), (10, 5), (15, 6)):
        assert traced(f"D{n}Q", "released", 6)[2].n_actions == pong_q
        assert traced(f"D{n}Q", "released", 4)[2].n_actions == 4
        # the D output's head still maps those readouts to all six actions
        assert traced(f"C{n}D", "released", 6)[2].circuit.n_readouts == pong_q
        assert traced(f"C{n}D", "released", 6)[0] == (3, 6)


def test_unbatched_observation_gives_one_row_of_q_values():
    net = net_for("D5D", "released", 6)
    params = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, *ATARI), jnp.uint8))
    q = jax.eval_shape(net.apply, params, jax.ShapeDtypeStruct(ATARI, jnp.uint8))
    assert q.shape == (6,)
    q = jax.eval_shape(net.apply, params, jax.ShapeDtypeStruct((2, 3, *ATARI), jnp.uint8))
    assert q.shape == (2, 3, 6)


FORWARDS = [("D5Q", "paper", 6), ("C5D", "released", 6), ("D10Q", "paper", 4)]
ALL_FORWARDS = [(v, a, n) for v in PAPER_VARIANTS for a in ARCHS for n in GAMES.values()]


def check_forward(variant: str, arch: str, actions: int) -> None:
    net = net_for(variant, arch, actions)
    obs = frames(2)
    q, params = initialised(net, obs)
    assert q.shape == (2, net.n_actions) and q.dtype == jnp.float32
    assert np.all(np.isfinite(q))
    assert not np.allclose(q[0], q[1])  # the two frames give different values
    if parse_variant(variant).output == "Q":  # <Z> readouts
        assert np.all(np.abs(q) <= 1 + 1e-5)
    p = params["params"]
    w = p["circuit_weights"]
    assert np.all((w >= 0) & (w <= 2 * np.pi))  # uniform(0, 2pi), the released code's init
    # an independent reference: the encoder's outputs drive the circuit, simulated in Cirq
    angles = net.module.encoder.apply({"params": p["encoder"]}, obs[:1])
    _, z = cirq_reference(net.circuit, np.asarray(angles[0]), np.asarray(w))
    if "head" in p:
        z = z @ np.asarray(p["head"]["kernel"]) + np.asarray(p["head"]["bias"])
    np.testing.assert_allclose(q[0], z, atol=1e-4)


@pytest.mark.parametrize("variant,arch,actions", [
    FORWARDS[0], pytest.param(*FORWARDS[1], marks=pytest.mark.slow), FORWARDS[2]])
def test_real_forward_on_uint8_frames_is_finite(variant, arch, actions):
    check_forward(variant, arch, actions)


@pytest.mark.slow
@pytest.mark.parametrize("variant,arch,actions", ALL_FORWARDS)
def test_real_forward_every_variant(variant, arch, actions):
    check_forward(variant, arch, actions)


# ---------------------------------------------------------------------------- 2. gradients


def random_params(net: QNetwork, obs: jnp.ndarray, seed: int = 0) -> dict:
    """Parameters of net's shapes without compiling its init: glorot kernels, small biases,
    uniform(0, 2pi) circuit weights (as the real init) and unit output scales."""
    rng = np.random.default_rng(seed)
    shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), obs)

    def draw(path, leaf):
        name = path[-1].key
        if name == "kernel":
            limit = np.sqrt(6 / (math.prod(leaf.shape[:-1]) + leaf.shape[-1]))
            return rng.uniform(-limit, limit, leaf.shape).astype(np.float32)
        if name == "circuit_weights":
            return rng.uniform(0, 2 * np.pi, leaf.shape).astype(np.float32)
        if name == "output_scale":
            return np.ones(leaf.shape, np.float32)
        return rng.uniform(-0.1, 0.1, leaf.shape).astype(np.float32)

    return jax.tree_util.tree_map_with_path(draw, shapes)


def grads_per_diff(variant: str, obs: jnp.ndarray, actions: int = 4, arch: str = "paper",
                   params: dict | None = None, **options) -> tuple[dict, dict, dict]:
    """(grads, q, params): d(sum c * Q)/d(params) and Q for each diff method, at one params."""
    nets = {d: net_for(variant, arch, actions, obs.shape[1:], diff=d, **options) for d in DIFFS}
    if params is None:
        params = random_params(nets["adjoint"], obs)
    c = jnp.asarray(np.random.default_rng(3).normal(size=(obs.shape[0],
                                                           nets["adjoint"].n_actions)))
    grads, qs = {}, {}
    for d, net in nets.items():
        def loss(p, net=net):
            q = net.apply(p, obs)
            return jnp.sum(q * c), q
        grads[d], qs[d] = jit(jax.grad(loss, has_aux=True))(params)
    return grads, qs, params


def assert_grads_agree(grads: dict, rtol: float = 1e-4) -> None:
    ref = grads["backprop"]["params"]
    enc = jax.tree_util.tree_leaves(ref["encoder"])
    assert all(float(jnp.abs(g).max()) > 0 for g in enc)  # every encoder layer learns
    assert float(jnp.abs(ref["circuit_weights"]).max()) > 1e-3
    for d in ("adjoint", "parameter_shift"):
        for path, g in jax.tree_util.tree_leaves_with_path(grads[d]["params"]):
            r = functools.reduce(lambda t, k: t[k.key], path, ref)
            scale = float(jnp.abs(r).max())
            np.testing.assert_allclose(g, r, atol=rtol * scale, rtol=0,
                                       err_msg=f"{d} {jax.tree_util.keystr(path)}")


def test_gradients_reach_encoder_and_circuit_and_agree_across_diff_methods():
    # D5Q at 4 actions: pooling (negated exponents) and a QCNN with shared exponents
    grads, qs, params = grads_per_diff("D5Q", frames(2))
    assert_grads_agree(grads)
    for d in ("adjoint", "parameter_shift"):
        np.testing.assert_allclose(qs[d], qs["backprop"], atol=1e-5)
    g = grads["adjoint"]["params"]
    assert g["circuit_weights"].shape == params["params"]["circuit_weights"].shape


@pytest.mark.slow
@pytest.mark.parametrize("variant,arch,obs_shape", [("D5D", "paper", ATARI),
                                                    ("D5Q", "paper", VECTOR),
                                                    ("D5D", "released", VECTOR),
                                                    ("C5Q", "released", ATARI)])
def test_gradients_agree_more_models(variant, arch, obs_shape):
    obs = frames(2) if obs_shape == ATARI else vectors(3)
    grads, _, _ = grads_per_diff(variant, obs, 6, arch)
    assert_grads_agree(grads)


# ---------------------------------------------------------------------------- 3. counts


def test_parameter_counts_are_within_the_papers_orders_of_magnitude():
    for arch in ARCHS:
        for actions in GAMES.values():
            for variant in PAPER_VARIANTS:
                counts = traced(variant, arch, actions)[1]
                assert 1e3 <= counts["encoder_params"] < 1e5, (variant, arch, counts)
                assert 1e1 <= counts["circuit_params"] < 1e3, (variant, arch, counts)
                assert counts["total_params"] == (counts["encoder_params"]
                                                  + counts["circuit_params"]
                                                  + counts["head_params"])
    for actions in GAMES.values():
        assert 1e5 <= classical_counts("classical", actions)["total_params"] < 1e7
        assert 1e5 <= classical_counts("nature", actions)["total_params"] < 1e7
        assert 1e3 <= classical_counts("classical-small", actions)["total_params"] < 1e5


def test_parameter_counts_by_hand():
    # paper D5Q, Breakout: AvgPool 84->21, Dense(1764 -> 8), Dense(8 -> 3 * 24 = 72);
    # circuit QCNN 15 + 3 HEA x 24 + pool 6 + QCNN 15 (5 -> 4 qubits)
    counts = traced("D5Q", "paper", 4)[1]
    assert counts["encoder_params"] == 21 * 21 * 4 * 8 + 8 + 8 * 72 + 72
    assert counts["circuit_params"] == 15 + 3 * 24 + 6 + 15
    # paper D10D, Pong: circuit QCNN 15 + 3 HEA x 54, head Dense(10 -> 6)
    counts = traced("D10D", "paper", 6)[1]
    assert counts["circuit_params"] == 15 + 3 * 54 and counts["head_params"] == 10 * 6 + 6
    # released C10Q: convs 32 8x8/6, 64 4x4/4, 64 3x3/2 on 84 -> 14 -> 3 -> 1, Dense(64 -> 108);
    # circuit QCNN 15, pool 6, QCNN 15, HEA(5) 24 (the authors' free_params)
    counts = traced("C10Q", "released", 4)[1]
    conv = (8 * 8 * 4 * 32 + 32) + (4 * 4 * 32 * 64 + 64) + (3 * 3 * 64 * 64 + 64)
    assert counts["encoder_params"] == conv + 64 * 108 + 108
    assert counts["circuit_params"] == 15 + 6 + 15 + 24 and counts["head_params"] == 0
    # released D15D, Pong: HEA on 6 qubits (30) after the pooling; 6 readouts -> Dense(6)
    counts = traced("D15D", "released", 6)[1]
    assert counts["circuit_params"] == 15 + 6 + 15 + 30 and counts["head_params"] == 6 * 6 + 6
    # the paper's classical network: 4 convs 84 -> 20 -> 9 -> 7 -> 5, dense 1024, 512, A
    conv = ((8 * 8 * 4 * 32 + 32) + (4 * 4 * 32 * 64 + 64) + (3 * 3 * 64 * 128 + 128)
            + (3 * 3 * 128 * 128 + 128))
    dense = (5 * 5 * 128 * 1024 + 1024) + (1024 * 512 + 512) + (512 * 4 + 4)
    assert classical_counts("classical", 4)["total_params"] == conv + dense


@functools.cache
def classical_counts(name: str, actions: int) -> dict:
    net = net_for(name, "paper", actions)
    params = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, *ATARI), jnp.uint8))
    counts = net.param_counts(params)
    assert net.circuit is None and counts["circuit_params"] == 0
    last = 32 if name == "classical-small" else 512  # the output layer is Dense(last -> A)
    assert counts["head_params"] == last * actions + actions
    return counts


REUPLOAD_ROWS = (("C4D", 5), ("C5D", 5), ("C5D", 1), ("C5D", 10), ("C8D", 5), ("C5Q", 5),
                 ("D5D", 5))


def reupload_counts_lines() -> list[str]:
    """The re-uploading hybrid's section: Breakout (4 actions) and Pong's reduced set (3)."""
    lines = ['## The re-uploading hybrid (`--arch reupload`, docs/model.md section 8)', "",
             "Nature DQN trunk, Dense(n L), the circuit's 3n(L+1) weights, <Z> of every qubit",
             "then Dense(A) (D) or <Z> of qubits 0..A-1 (Q); `--input-scaling` adds n L",
             "circuit parameters. B: Breakout (4 actions); P3: Pong with `--actions reduced`",
             "(NOOP, RIGHT, LEFT). Variant names as for the paper's circuits: `{D|C}{n}{D|Q}` =",
             "the paper's dense trunk or the conv trunk (Nature DQN on Atari, the small-frame",
             "convs on MinAtar; CartPole always the vector trunk), n qubits, Dense head or",
             "quantum readout; `--layers L` (default 5).", "",
             "| variant | qubits | layers L | encoder | circuit | circuit + input scaling "
             "| head (B / P3) | total (B / P3) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for variant, layers in REUPLOAD_ROWS:
        counts = []
        for actions, scaling in ((4, False), (3, False), (4, True)):
            net = net_for(variant, "reupload", actions, layers=layers, input_scaling=scaling)
            shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0),
                                    jnp.zeros((1, *ATARI), jnp.uint8))
            counts.append(net.param_counts(shapes))
        b, p, s = counts
        n = parse_variant(variant).qubits
        assert b["circuit_params"] == 3 * n * (layers + 1)
        assert s["circuit_params"] == b["circuit_params"] + n * layers
        lines.append(f"| {variant} | {n} | {layers} | {b['encoder_params']:,} "
                     f"| {b['circuit_params']:,} | {s['circuit_params']:,} "
                     f"| {b['head_params']:,} / {p['head_params']:,} "
                     f"| {b['total_params']:,} / {p['total_params']:,} |")
    return [*lines, ""]


PQC_ROWS = ((4, 5, 2), (4, 1, 2), (4, 10, 2), (5, 5, 2), (6, 2, 3))


def pqc_counts_lines() -> list[str]:
    """The pure quantum Q-network's section (CartPole's 4-number observation)."""
    lines = ["## The pure quantum Q-network (`--variant pqc`, docs/model.md section 9)", "",
             "No encoder: on CartPole (A = 2 actions; a 3-action row for the count's sake)",
             "the observation's 4 numbers go straight into n qubits (`--qubits`, at least 4)",
             "over L layers (`--layers`). Counted by hand: an input scale per layer and qubit",
             "(L n), an RY and an RZ weight per layer and qubit (2 L n) and an output scale per",
             "action (A); all of it is `circuit_params`.", "",
             "| qubits n | layers L | actions A | input scales L n | weights 2 L n "
             "| output scales A | total |",
             "|---:|---:|---:|---:|---:|---:|---:|"]
    for n, layers, actions in PQC_ROWS:
        net = make_q_network(ModelConfig(variant="pqc", arch="pqc", qubits=n, layers=layers,
                                         engine="pairs"), (4,), actions)
        counts = net.param_counts(jax.eval_shape(net.init, jax.random.PRNGKey(0),
                                                 jnp.zeros((1, 4))))
        by_hand = (layers * n, 2 * layers * n, actions)
        assert counts["total_params"] == counts["circuit_params"] == sum(by_hand)
        lines.append(f"| {n} | {layers} | {actions} | {by_hand[0]} | {by_hand[1]} "
                     f"| {by_hand[2]} | {sum(by_hand)} |")
    return [*lines, ""]


def render_counts_doc() -> str:
    """docs/parameter_counts.md, from the same eval_shape counts the dry run prints."""
    head = ("| variant | qubits | encoder | circuit (B / P) | head (B / P) | total (B / P) "
            "| Q-values (B / P) |\n|---|---:|---:|---:|---:|---:|---:|\n")
    lines = [
        "# Parameter counts",
        "",
        "Exact parameter counts of every Q-network on Atari's 84x84x4 frames, for Breakout",
        "(B, 4 actions) and Pong (P, 6 actions). Each number is what",
        "`python -m experiments.atari --variant V --game G [--arch released] --dry-run`",
        "prints as `encoder_params`, `circuit_params`, `head_params`, `total_params` and",
        "`q_values` (the Q-values the agent chooses among). The paper states orders of",
        "magnitude: encoder ~10^4, circuit ~10^2, classical ~10^6 parameters.",
        "",
        "Regenerate this page with `python tests/test_models.py`; the tests check that it",
        "is current.",
        "",
    ]
    titles = {"paper": 'Hybrid variants, architecture "paper" (the default)',
              "released": 'Hybrid variants, architecture "released" (`--arch released`)'}
    for arch in ARCHS:
        lines += [f"## {titles[arch]}", "", head.rstrip("\n")]
        for variant in PAPER_VARIANTS:
            (_, b, net_b), (_, p, net_p) = traced(variant, arch, 4), traced(variant, arch, 6)
            assert b["encoder_params"] == p["encoder_params"]
            qv = f"{net_b.n_actions} / {net_p.n_actions}"
            lines.append(
                f"| {variant} | {parse_variant(variant).qubits} | {b['encoder_params']:,} "
                f"| {b['circuit_params']:,} / {p['circuit_params']:,} "
                f"| {b['head_params']:,} / {p['head_params']:,} "
                f"| {b['total_params']:,} / {p['total_params']:,} | {qv} |")
        lines.append("")
    lines += reupload_counts_lines()
    lines += pqc_counts_lines()
    lines += ["## Classical networks", "",
              "| network | body (B / P) | output layer (B / P) | total (B / P) |",
              "|---|---:|---:|---:|"]
    for name in CLASSICAL:
        b, p = classical_counts(name, 4), classical_counts(name, 6)
        lines.append(f"| {name} | {b['encoder_params']:,} / {p['encoder_params']:,} "
                     f"| {b['head_params']:,} / {p['head_params']:,} "
                     f"| {b['total_params']:,} / {p['total_params']:,} |")
    lines += ["",
              "A classical network's body is reported as `encoder_params` and its last",
              "Dense(A) layer as `head_params`. A hybrid's `circuit_params` includes the",
              "trainable `output_scale` when `--output-scaling` is on. The released Q output",
              "reads only min(A, 5) qubits (min(A, 6) at 15 qubits), hence 5 Q-values on Pong.",
              ""]
    return "\n".join(lines)


def test_parameter_counts_doc_is_current():
    assert DOC.read_text() == render_counts_doc(), "run `python tests/test_models.py`"


# ---------------------------------------------------------------------------- 4. tfq_sorted


def test_tfq_sorted_mapping_by_hand_5_qubits():
    circuit = build_circuit("released", 5, 4, "Q", symbol_order="tfq_sorted")
    assert (circuit.n_inputs, circuit.n_weights) == (48, 39)
    enc, qcnn = circuit.layers[0], circuit.layers[1]
    assert (enc.name, qcnn.name) == ("encoding", "qcnn")
    # 'q9' sorts last of q0..q86: encoding angle 9 (ry on qubit 4) reads column 86, the
    # last weight
    assert enc.parametric[9].name == "ry" and enc.parametric[9].qubits == (4,)
    assert enc.slots[0][9] == 86
    # 'q48' (the QCNN's first exponent) follows q0, q1 q10-q19, q2 q20-q29, q3 q30-q39,
    # q4 q40-q47 = 1 + 11 + 11 + 11 + 9 = 43 names: column 43, an encoder output
    assert qcnn.slots[0][0] == 43 < circuit.n_inputs
    # 'q0' and 'q1' keep their columns; 'q10' is third; 'q2' follows q1 and q10..q19
    assert enc.slots[0][:3] == (0, 1, 12) and enc.slots[0][10] == 2


def test_tfq_sorted_mapping_by_hand_10_qubits():
    circuit = build_circuit("released", 10, 4, "Q", symbol_order="tfq_sorted")
    assert (circuit.n_inputs, circuit.n_weights) == (108, 60)
    enc, qcnn = circuit.layers[0], circuit.layers[1]
    # 'q108' (the first weight) follows q0, q1, q10, q100-q107: column 11
    assert qcnn.slots[0][0] == 11
    # 'q2' follows q0, q1, q10-q19, q100-q167 = 1 + 1 + 10 + 68 names: column 80
    assert enc.slots[0][2] == 80


@pytest.mark.parametrize("n", [5, 10, 15])
def test_tfq_sorted_permutes_the_plain_circuits_slots(n):
    plain = build_circuit("released", n, 6, "D")
    tfq = build_circuit("released", n, 6, "D", symbol_order="tfq_sorted")
    column = tfq_columns(plain.n_params)
    assert sorted(column) == list(range(plain.n_params))
    perm = tfq_sorted_permutation(plain.n_params)
    np.testing.assert_array_equal(perm, column)
    for a, b in zip(plain.layers, tfq.layers, strict=True):
        assert a.gates == b.gates
        assert b.slots == tuple(tuple(int(column[k]) for k in row) for row in a.slots)
    trainable = np.concatenate([layer.slot_array().ravel() for layer in tfq.layers[1:]])
    if n >= 10:  # every gate after the encoder is driven by an encoder output (docs/model.md §3)
        assert trainable.max() < tfq.n_inputs
    else:
        assert trainable.min() < tfq.n_inputs <= trainable.max()


def tfq_columns(n_symbols: int) -> np.ndarray:
    """columns[k] = the input column TFQ feeds to symbol q{k}: its rank among sorted names."""
    names = sorted(f"q{k}" for k in range(n_symbols))
    return np.asarray([names.index(f"q{k}") for k in range(n_symbols)])


def test_tfq_sorted_model_is_the_plain_circuit_on_sorted_columns():
    plain = net_for("D5Q", "released", 4, VECTOR)
    tfq = net_for("D5Q", "released", 4, VECTOR, symbol_order="tfq_sorted")
    obs = vectors(3)
    params = random_params(plain, obs)
    n_in = plain.circuit.n_inputs
    columns = tfq_columns(plain.circuit.n_params)
    run = compile_circuit(plain.circuit)

    @jit
    def check(p):
        angles = plain.module.encoder.apply({"params": p["params"]["encoder"]}, obs)
        w = p["params"]["circuit_weights"]
        cols = jnp.concatenate([angles, jnp.broadcast_to(w, (len(obs), w.size))], axis=1)
        symbols = cols[:, columns]  # per sample: some "weights" are now encoder outputs
        by_hand = jax.vmap(lambda x: run(x[None, :n_in], x[n_in:])[0])(symbols)
        return plain.apply(p, obs), tfq.apply(p, obs), by_hand

    q_plain, q_tfq, by_hand = check(params)
    assert q_tfq.shape == q_plain.shape == (3, 4)
    np.testing.assert_allclose(q_tfq, by_hand, atol=1e-5)
    assert float(jnp.abs(q_tfq - q_plain).max()) > 1e-2


def test_tfq_sorted_needs_the_released_arch():
    with pytest.raises(ValueError, match="released"):
        net_for("D5Q", "paper", 4, symbol_order="tfq_sorted")


# ---------------------------------------------------------------------------- 5. options


def test_future_work_options_are_off_by_default():
    config = ModelConfig()
    assert (config.identity_init, config.reupload, config.output_scaling) == (False,) * 3
    assert config.symbol_order == "circuit" and config.arch == "paper"
    net = traced("D5Q", "paper", 4)[2]
    assert net.circuit.ties == () and net.circuit.zero_weights == ()
    assert net.circuit == build_circuit("paper", 5, 4, "Q")
    params = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, *ATARI), jnp.uint8))
    assert set(params["params"]) == {"encoder", "circuit_weights"}


def encoding_only(n: int):
    """The encoding layers alone (3 HEA layers on inputs) with <Z> on every qubit."""
    stack = LayerStack(n)
    stack.add("encoding", [(hea_layer(list(range(n))), "input")], repeats=3)
    return stack.build(tuple((q,) for q in range(n)), f"encoding-{n}q")


def test_identity_init_starts_the_trainable_part_as_the_identity():
    net = net_for("D5D", "paper", 4, VECTOR, identity_init=True)
    circuit = net.circuit
    assert circuit.ties and circuit.zero_weights
    reference = encoding_only(5)
    assert reference.n_inputs == circuit.n_inputs
    ties = np.asarray(circuit.ties)
    run, run_reference = compile_circuit(circuit), compile_circuit(reference)

    @jit
    def check(key, obs):
        q, params = net.module.init_with_output(key, obs)
        p = params["params"]
        angles = net.module.encoder.apply({"params": p["encoder"]}, obs)
        w = p["circuit_weights"]
        # one changed weight (an HEA angle whose dagger keeps its old value)
        moved = run(angles, w.at[int(ties[0, 1])].add(0.5))
        return q, p, run(angles, w), run_reference(angles, jnp.zeros(0)), moved

    q, p, z, z_enc, moved = check(jax.random.PRNGKey(0), vectors(3))
    w = p["circuit_weights"]
    np.testing.assert_array_equal(w[ties[:, 0]], w[ties[:, 1]])
    assert np.all(w[np.asarray(circuit.zero_weights)] == 0)
    assert len(np.unique(np.asarray(w))) > len(w) // 3  # the rest stays random
    np.testing.assert_allclose(z, z_enc, atol=2e-5)
    # the model's Q-values are its head on the encoding layers' readouts
    head = p["head"]
    np.testing.assert_allclose(q, z_enc @ head["kernel"] + head["bias"], atol=1e-4)
    assert float(jnp.abs(moved - z_enc).max()) > 1e-2  # no longer the identity


def test_identity_init_needs_the_paper_arch():
    with pytest.raises(ValueError, match="paper"):
        net_for("D5D", "released", 4, identity_init=True)


def test_reupload_keeps_the_inputs_and_adds_gates():
    plain = build_circuit("paper", 5, 4, "D")
    re = build_circuit("paper", 5, 4, "D", reupload=True)
    assert (re.n_inputs, re.n_weights) == (plain.n_inputs, plain.n_weights)
    # three encoding HEA layers before each of the three trainable HEA layers
    assert re.gate_count() == plain.gate_count() + 9 * len(hea_layer(list(range(5))).gates)
    used = np.concatenate([layer.slot_array().ravel() for layer in re.layers])
    inputs = used[used < re.n_inputs]
    assert np.all(np.bincount(inputs, minlength=re.n_inputs) == 4)  # encoded, then 3 uploads


@pytest.mark.slow  # out of make test (CI time): ~40 s of compile
def test_reupload_gradients_agree_and_outputs_differ():
    obs = vectors(3)
    plain = net_for("D5D", "paper", 4, VECTOR)
    q_plain, params = initialised(plain, obs)  # the same parameters fit both circuits
    grads, qs, _ = grads_per_diff("D5D", obs, 4, params=params, reupload=True)
    assert_grads_agree(grads)
    assert float(jnp.abs(qs["adjoint"] - q_plain).max()) > 1e-2


def test_output_scaling_is_a_trainable_scale_on_the_readouts():
    net = net_for("D5Q", "paper", 4, VECTOR, output_scaling=True)
    obs = vectors(3)
    s = jnp.asarray([2.0, -1.0, 0.5, 3.0])

    @jit
    def check(key):
        q, params = net.module.init_with_output(key, obs)

        def with_scale(scale):
            inner = {**params["params"], "output_scale": scale}
            return net.apply({**params, "params": inner}, obs)

        return q, params, with_scale(2 * params["params"]["output_scale"]), with_scale(s)

    q, params, doubled, scaled = check(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(params["params"]["output_scale"], np.ones(4, np.float32))
    counts = net.param_counts(params)
    assert counts["circuit_params"] == traced("D5Q", "paper", 4)[1]["circuit_params"] + 4
    assert float(jnp.abs(q).max()) > 1e-3
    np.testing.assert_allclose(doubled, 2 * q, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(scaled, q * s, rtol=1e-6, atol=1e-7)


def test_hybrid_module_fields():
    net = traced("C10D", "paper", 6)[2]
    assert isinstance(net.module, HybridQNetwork)
    assert net.module.output == "D" and net.module.n_actions == 6 and net.module.obs_ndim == 3
    assert net_for("D5Q", "paper", 4, VECTOR).module.obs_ndim == 1


if __name__ == "__main__":
    DOC.write_text(render_counts_doc())
    print(f"wrote {DOC}", file=sys.stderr)

"""The pure quantum Q-network (docs/model.md section 9) against an independent Cirq build written
from the spec: the circuit on every engine that may run it, its gradients three ways and by
finite differences, the model end to end, its parameters, its rate groups and CartPole's
`--protocol cleanqrl`.

Planted bugs each test caught (one at a time, then restored) are listed in the branch's
report and in the docstrings below.
"""

import dataclasses

import cirq
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from experiments import cartpole
from qrl.agents.config import DDQNConfig
from qrl.agents.layer_groups import layer_groups
from qrl.agents.update import _update_target, make_optimizer
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, make_q_network, resolve_model
from qrl.quantum import build_circuit
from qrl.quantum.engines.readouts import batched_readouts
from qrl.quantum.engines.shots import shot_readouts
from qrl.train.hardware_bill import updates_in_run

EXACT = [("pairs", "adjoint"), ("pairs", "parameter_shift"), ("pairs", "backprop"),
         ("blocks", "adjoint"), ("blocks", "backprop"), ("heisenberg", "adjoint"),
         ("heisenberg", "backprop"), ("host", "adjoint")]
"""Every (engine, diff) the registry allows for exact readouts on the CPU."""


def cirq_pqc(angles: np.ndarray, w: np.ndarray, n_actions: int,
             n_qubits: int | None = None) -> np.ndarray:
    """<Z_a>, a < A, of the spec's circuit written in Cirq: angles[l, i] the RX angle of qubit i
    in layer l (i < angles.shape[1]; further qubits get no RX), w[l, 0:n] the RYs, w[l, n:2n]
    the RZs, then CZ(i, (i+1) mod n) for every i (one CZ for n = 2)."""
    n_layers, d = angles.shape
    n = n_qubits or d
    q = cirq.LineQubit.range(n)
    ops = []
    for layer in range(n_layers):
        ops += [cirq.rx(angles[layer, i]).on(q[i]) for i in range(d)]
        ops += [cirq.ry(w[layer, i]).on(q[i]) for i in range(n)]
        ops += [cirq.rz(w[layer, n + i]).on(q[i]) for i in range(n)]
        pairs = [(0, 1)] if n == 2 else [(i, (i + 1) % n) for i in range(n)]
        ops += [cirq.CZ(q[a], q[b]) for a, b in pairs]
    state = cirq.Simulator(dtype=np.complex128).simulate(
        cirq.Circuit(ops), qubit_order=q).final_state_vector
    order = {b: j for j, b in enumerate(q)}
    return np.asarray([cirq.Z(q[a]).expectation_from_state_vector(state, order).real
                       for a in range(n_actions)])


def spec_values(n, layers, batch, seed):
    """Random angles[B, L, n] and weights w[L, 2n]."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (batch, layers, n)),
            rng.uniform(-np.pi, np.pi, (layers, 2 * n)))


def as_inputs(angles, w):
    """The circuit's inputs (number l*n + i) and weights (2n*l + i: RY, 2n*l + n + i: RZ)."""
    return angles.reshape(angles.shape[0], -1), w.reshape(-1)


def test_layout_and_sizes():
    """Planted: RZ numbered before RY; the CZ cycle without its closing CZ(n-1, 0);
    a second CZ(1, 0) at n = 2; readouts on every qubit."""
    c = build_circuit("pqc", 4, 2, "Q", layers=5)
    assert (c.n_inputs, c.n_weights, c.readouts) == (20, 40, ((0,), (1,)))
    gates = [(g.name, g.qubits, idx) for g, idx, _ in c.unrolled()]
    layer1 = gates[16:32]  # 4 RX, 4 RY, 4 RZ, 4 CZ per layer
    assert layer1[:4] == [("rx", (i,), 4 + i) for i in range(4)]
    assert layer1[4:8] == [("ry", (i,), 20 + 8 + i) for i in range(4)]
    assert layer1[8:12] == [("rz", (i,), 20 + 12 + i) for i in range(4)]
    assert [g[1] for g in layer1[12:]] == [(0, 1), (1, 2), (2, 3), (3, 0)]
    assert sum(g[0] == "cz" for g in gates) == 20 and len(gates) == 5 * 16
    two = build_circuit("pqc", 2, 2, "Q", layers=3)
    assert [g.qubits for g, _, _ in two.unrolled() if g.name == "cz"] == [(0, 1)] * 3
    for args, words in [((2, 3, "Q"), "3 actions need 1..2"), ((4, 2, "D"), "output Q"),
                        ((1, 1, "Q"), "2..16 qubits")]:
        with pytest.raises(ValueError, match=words):
            build_circuit("pqc", *args, layers=2)
    with pytest.raises(ValueError, match="at least 1"):
        build_circuit("pqc", 4, 2, "Q", layers=0)


FAST_READOUTS = {("pairs", "adjoint", 4), ("pairs", "parameter_shift", 4),
                 ("blocks", "adjoint", 4), ("heisenberg", "adjoint", 4), ("host", "adjoint", 4),
                 ("pairs", "adjoint", 2)}  # the rest: make test-slow (CI time)


@pytest.mark.parametrize("engine,diff,n,layers,actions", [
    case if case[:3] in FAST_READOUTS else pytest.param(*case, marks=pytest.mark.slow)
    for case in [(e, d, *size) for e, d in EXACT for size in [(4, 5, 2), (2, 3, 2), (3, 2, 3)]]
])
def test_readouts_match_cirq_on_every_engine(engine, diff, n, layers, actions):
    """complex64 at 1e-4. Planted: RX on qubit (i+1) mod n; inputs read as i*L + l."""
    angles, w = spec_values(n, layers, 3, seed=10 * n + layers)
    inputs, weights = as_inputs(angles, w)
    circuit = build_circuit("pqc", n, actions, "Q", layers=layers)
    run = jax.jit(batched_readouts(circuit, diff, jnp.complex64, True, engine))
    got = np.asarray(run(jnp.asarray(inputs, jnp.float32), jnp.asarray(weights, jnp.float32)))
    for b in range(3):
        np.testing.assert_allclose(got[b], cirq_pqc(angles[b], w, actions), atol=1e-4)


def complex128_grads(circuit, engine, diff, inputs, weights, c):
    run = batched_readouts(circuit, diff, jnp.complex128, True, engine)
    return jax.jit(jax.grad(lambda i, w: (run(i, w) @ c).sum(), argnums=(0, 1)))(inputs,
                                                                                  weights)


@pytest.mark.parametrize("engine,diff", [
    case if case in (("pairs", "adjoint"), ("pairs", "parameter_shift"))
    else pytest.param(*case, marks=pytest.mark.slow)  # CI time (host: float64 handlers)
    for case in EXACT])
def test_complex128_readouts_and_gradients_match_cirq_and_finite_differences(engine, diff):
    """Readouts at 1e-9; the gradient of a weighted sum of readouts (inputs and weights) by
    this engine and diff equals central differences of the Cirq build at 1e-6 and jax.grad
    of the pairs engine at 1e-9. Planted: the shift rule's RZ coefficient 1% off."""
    n, layers, actions = 3, 2, 2
    angles, w = spec_values(n, layers, 2, seed=5)
    circuit = build_circuit("pqc", n, actions, "Q", layers=layers)
    with jax.enable_x64(True):
        inputs, weights = (jnp.asarray(a) for a in as_inputs(angles, w))
        c = jnp.asarray(np.random.default_rng(1).normal(size=actions))
        run = jax.jit(batched_readouts(circuit, diff, jnp.complex128, True, engine))
        out = np.asarray(run(inputs, weights))
        for b in range(2):
            np.testing.assert_allclose(out[b], cirq_pqc(angles[b], w, actions), atol=1e-9)
        gi, gw = complex128_grads(circuit, engine, diff, inputs, weights, c)
        ri, rw = complex128_grads(circuit, "pairs", "backprop", inputs, weights, c)
        np.testing.assert_allclose(np.asarray(gi), np.asarray(ri), atol=1e-9)
        np.testing.assert_allclose(np.asarray(gw), np.asarray(rw), atol=1e-9)
    c = np.asarray(c)

    def cost(a, ww):
        return sum(cirq_pqc(a[b], ww, actions) @ c for b in range(2))

    eps = 1e-6
    assert np.abs(np.asarray(gw)).max() > 1e-2 and np.abs(np.asarray(gi)).max() > 1e-2
    for j in range(w.size):
        e = np.zeros(w.size)
        e[j] = eps
        fd = (cost(angles, w + e.reshape(w.shape)) - cost(angles, w - e.reshape(w.shape))) / (
            2 * eps)
        assert np.isclose(float(gw[j]), fd, atol=1e-6), j
    for b, k in [(0, 0), (1, circuit.n_inputs - 1), (1, 4)]:
        e = np.zeros(angles.shape)
        e[b].reshape(-1)[k] = eps
        fd = (cost(angles + e, w) - cost(angles - e, w)) / (2 * eps)
        assert np.isclose(float(gi[b, k]), fd, atol=1e-6), (b, k)


def test_shots_estimate_the_cirq_readouts():
    """The N-shot engine (--shots) on this circuit: each estimate within 5 standard errors."""
    angles, w = spec_values(4, 2, 2, seed=3)
    inputs, weights = as_inputs(angles, w)
    circuit = build_circuit("pqc", 4, 2, "Q", layers=2)
    shots = 20_000
    run = jax.jit(shot_readouts(circuit, shots, jnp.complex64))
    got = np.asarray(run(jnp.asarray(inputs, jnp.float32), jnp.asarray(weights, jnp.float32),
                         jax.random.key(0)))
    for b in range(2):
        ref = cirq_pqc(angles[b], w, 2)
        assert np.all(np.abs(got[b] - ref) < 5 * np.sqrt((1 - ref ** 2) / shots) + 1e-3)


def random_params(net, obs_size, seed):
    """The model's parameters, every one drawn at random (so no scale is a silent 1)."""
    params = net.init(jax.random.key(seed), jnp.zeros((1, obs_size)))
    rng = np.random.default_rng(seed)
    return jax.tree_util.tree_map(
        lambda p: jnp.asarray(rng.uniform(-2, 2, p.shape), p.dtype), params)


@pytest.mark.parametrize("qubits,layers", [(None, 5),
                                           pytest.param(6, 2, marks=pytest.mark.slow)])
def test_model_is_arctan_scaled_circuit_times_output_scale(qubits, layers):
    """Q(s) = o * <Z>(lambda[l, i] arctan(s_i)), with Cirq; 6 qubits: the extra two get no
    RX (CleanQRL's loop over the observation). Planted: tanh for arctan; lambda indexed
    [i, l]; the output scale left out."""
    net = make_q_network(ModelConfig(variant="pqc", arch="pqc", qubits=qubits,
                                     layers=layers, engine="pairs"), (4,), 2)
    n = qubits or 4
    params = random_params(net, 4, seed=layers)
    obs = np.random.default_rng(0).normal(0, 2, (3, 4)).astype(np.float32)
    q = np.asarray(net.apply(params, jnp.asarray(obs)))
    p = jax.tree_util.tree_map(np.asarray, params["params"])
    lam = p["input_scale"].reshape(layers, n)
    w = p["circuit_weights"].reshape(layers, 2 * n)
    for b in range(3):
        angles = lam[:, :4] * np.arctan(obs[b].astype(np.float64))[None, :]
        ref = p["output_scale"] * cirq_pqc(angles, w, 2, n_qubits=n)
        np.testing.assert_allclose(q[b], ref, atol=1e-4)
    assert net.apply(params, jnp.asarray(obs[0])).shape == (2,)  # one observation, unbatched


@pytest.mark.parametrize("qubits,layers,actions,count", [(4, 5, 2, 62), (4, 1, 2, 14),
                                                          (5, 3, 2, 47), (6, 2, 3, 39)])
def test_parameter_counts_and_initial_values(qubits, layers, actions, count):
    """L n + 2 L n + A, counted by hand (docs/parameter_counts.md). Planted: weights drawn in
    [0, 2 pi) (the hybrids' init); an input scale per qubit only."""
    net = make_q_network(ModelConfig(variant="pqc", arch="pqc", qubits=qubits, layers=layers,
                                     engine="pairs"), (4,), actions)
    shapes = jax.eval_shape(net.init, jax.random.key(1), jnp.zeros((1, 4)))
    assert net.param_counts(shapes) == {"encoder_params": 0, "circuit_params": count,
                                        "head_params": 0, "total_params": count}
    if (qubits, layers) != (4, 5):
        return  # the values: once (an init compiles the circuit)
    params = net.init(jax.random.key(1), jnp.zeros((1, 4)))
    p = params["params"]
    assert p["input_scale"].shape == (layers * qubits,) and bool(jnp.all(p["input_scale"] == 1))
    assert p["output_scale"].shape == (actions,) and bool(jnp.all(p["output_scale"] == 1))
    w = np.asarray(p["circuit_weights"])
    assert w.shape == (2 * qubits * layers,)
    assert w.min() >= -np.pi and w.max() < np.pi and w.min() < -0.5  # uniform(-pi, pi)


def test_refusals_are_one_line_config_errors():
    base = dict(variant="pqc", arch="pqc", engine="pairs")
    cases = [(dict(base, qubits=3), (4,), "fewer than the observation's 4"),
             (dict(base), (10, 10, 4), "vector observations"),
             (dict(base, arch="released"), (4,), "not --arch released"),
             (dict(variant="D5Q", arch="pqc"), (4,), "use --variant pqc"),
             (dict(base, reupload=True), (4,), "--reupload"),
             (dict(base, init="uniform"), (4,), "--init"),
             (dict(base, qubits=2), (2,), "3 actions need")]
    for fields, shape, words in cases:
        with pytest.raises(ConfigError, match=words):
            make_q_network(ModelConfig(**fields), shape, 3 if "need" in words else 2)
    with pytest.raises(ConfigError, match="--qubits"):
        resolve_model(ModelConfig(variant="pqc", arch="pqc"))


def test_rate_groups_split_only_when_set_and_equal_one_adam_each():
    """Input scale 1e-3, weights 1e-3, output scale 0.1 (CleanQRL's groups) equal three
    independent Adams; without scale rates the labels and optimizer state are the old ones.
    Planted: output_scale left in "circuit" under a set rate; the split always on."""
    rng = np.random.default_rng(0)  # the model's parameter tree (test_parameter_counts...)
    params = {k: jnp.asarray(rng.uniform(-1, 1, size), jnp.float32) for k, size in
              (("input_scale", 8), ("circuit_weights", 16), ("output_scale", 2))}
    assert set(jax.tree_util.tree_leaves(layer_groups(params))) == {"circuit"}
    old = make_optimizer(DDQNConfig(lr_schedule="constant", lr_circuit=1e-2))
    inner = old.init(params).inner_state[1].inner_states
    assert set(inner) == {"trunk", "angles", "circuit", "head"}
    agent = cartpole.CLEANQRL_AGENT
    opt = make_optimizer(agent)
    state = opt.init(params)
    rates = {"input_scale": 1e-3, "circuit_weights": 1e-3, "output_scale": 0.1}
    refs = {k: optax.adam(r) for k, r in rates.items()}
    ref_states = {k: refs[k].init(params[k]) for k in rates}
    mine, ref = dict(params), dict(params)
    for step in range(3):
        grads = {k: jax.random.normal(jax.random.key(step), v.shape) for k, v in params.items()}
        updates, state = opt.update(grads, state, mine)
        mine = optax.apply_updates(mine, updates)
        for k in rates:
            upd, ref_states[k] = refs[k].update(grads[k], ref_states[k], ref[k])
            ref[k] = optax.apply_updates(ref[k], upd)
    for k in rates:
        np.testing.assert_allclose(mine[k], ref[k], rtol=1e-6, atol=1e-8)
    assert float(jnp.abs(mine["output_scale"] - params["output_scale"]).max()) > 0.2


def test_cleanqrl_protocol_maps_every_number_of_its_config():
    """CleanQRL's dqn_quantum_cartpole.yaml: 200k steps, 1 env, buffer 10000, gamma 0.99,
    batch 16, epsilon 1 -> 0.01 over 0.5 x steps, learning from step > 1000, an update per 3
    steps, DQN target, MSE, Adam 1e-3 / 1e-3 / 0.1; explicit flags override; other variants
    are refused. Planted: double target; epsilon over 100k steps whatever --steps;
    learning_starts 1000 (CleanQRL's number read as qrl's count: two updates early)."""
    def config(*argv):
        return cartpole.config_from_args(cartpole.parser().parse_args(list(argv)))

    c = config("--variant", "pqc", "--protocol", "cleanqrl")
    a = c.agent
    assert (c.total_frames, c.env.num_envs, a.buffer_size, a.gamma, a.batch_size) == (
        200_000, 1, 10_000, 0.99, 16)
    assert (a.epsilon_schedule, a.epsilon_start, a.epsilon_end, a.epsilon_duration) == (
        "linear", 1.0, 0.01, 100_000)
    assert (a.target, a.loss, a.optimizer, a.lr_schedule, a.train_freq) == (
        "dqn", "mse", "adam", "constant", 3)
    assert (a.learning_rate, a.lr_circuit, a.lr_input_scale, a.lr_output_scale) == (
        1e-3, None, 1e-3, 0.1)
    assert (c.model.arch, c.model.qubits, c.model.layers) == ("pqc", 4, 5)
    assert c.model.input_scaling and c.model.output_scaling
    # CleanQRL trains at 0-based steps g > 1000 with g % 3 == 0, g < total
    cleanqrl_updates = sum(1 for g in range(200_000) if g > 1000 and g % 3 == 0)
    assert updates_in_run(a, 1, 200_000) == cleanqrl_updates
    every = dataclasses.replace(a, train_freq=1)  # the start itself, not hidden by the period
    assert updates_in_run(every, 1, 5_000) == sum(1 for g in range(5_000) if g > 1000)
    # tau 1 every env step: the target is the online network after every update
    online, target = {"w": jnp.arange(3.0)}, {"w": jnp.zeros(3)}
    for step in range(1, 5):
        assert bool(jnp.all(_update_target(a, online, target, jnp.asarray(step))["w"]
                            == online["w"]))
    short = config("--variant", "pqc", "--protocol", "cleanqrl", "--steps", "3000",
                   "--batch-size", "32", "--lr-output-scale", "0.05", "--envs", "2")
    assert (short.agent.epsilon_duration, short.agent.batch_size,
            short.agent.lr_output_scale, short.env.num_envs) == (1500, 32, 0.05, 2)
    default = config("--variant", "pqc")
    assert default.agent == cartpole.CARTPOLE_AGENT and default.total_frames == 100_000
    assert config("--variant", "D5D").agent == cartpole.CARTPOLE_AGENT
    with pytest.raises(ConfigError, match="use --variant pqc"):
        config("--variant", "mlp", "--protocol", "cleanqrl")
    assert type(c).from_dict(c.to_dict()) == c  # config.json round trip

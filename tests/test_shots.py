"""Finite shots (docs/model.md §7): N-shot readouts, the shift rule on shots, the hardware bill."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents.config import DDQNConfig
from qrl.agents.schedules import updates_due
from qrl.errors import ConfigError
from qrl.models.encoders import VectorEncoder
from qrl.models.hybrid import HybridQNetwork
from qrl.models.qnetwork import ModelConfig, QNetwork, make_q_network
from qrl.models.variants import parse_variant
from qrl.quantum import compile_circuit
from qrl.quantum.circuit import Block, Gate, LayerStack
from qrl.quantum.engines.shots import check_shots, gate_parameter_occurrences, shot_readouts
from qrl.train.hardware_bill import hardware_bill, updates_in_run

READOUTS = ((0,), (1,), (0, 1))


def tiny_circuit():
    """2 inputs, 2 weights; weight 0 drives two gates (one scaled), so 5 occurrences."""
    stack = LayerStack(2)
    enc = Block("enc", (Gate("ry", (0,), 0), Gate("rx", (1,), 1)), 2)
    trained = Block("trained", (Gate("cnot", (0, 1)), Gate("ry", (0,), 0),
                                Gate("zz", (0, 1), 1), Gate("x", (1,), 0, 0.5)), 2)
    stack.add("enc", [(enc, "input")])
    stack.add("trained", [(trained, "weight")])
    return stack.build(READOUTS, "tiny")


def bell_circuit():
    """ry(input) on q0 then CNOT: at input pi/2 the state (|00> + |11>)/sqrt(2)."""
    stack = LayerStack(2)
    stack.add("enc", [(Block("enc", (Gate("ry", (0,), 0), Gate("cnot", (0, 1))), 1), "input")])
    return stack.build(READOUTS, "bell")


X = jnp.asarray([[0.7, -1.3]])
W = jnp.asarray([0.4, 1.1])
CT = jnp.asarray([1.0, -0.5, 0.8])  # a fixed linear combination of the three readouts


def test_occurrences_counted_from_the_circuit():
    assert gate_parameter_occurrences(tiny_circuit()) == {"inputs": 2, "weights": 3, "total": 5}


def test_estimates_converge_within_binomial_error_bars():
    c = tiny_circuit()
    exact = np.asarray(compile_circuit(c)(X, W))[0]
    var = 1.0 - exact**2                                   # one +-1 shot's variance
    reps = 400
    xs = jnp.repeat(X, reps, axis=0)                       # reps executions, own keys each
    spreads = {}
    for n in (100, 10_000):
        est = np.asarray(shot_readouts(c, n)(xs, W, jax.random.PRNGKey(n)))
        se = np.sqrt(var / n / reps)
        assert np.all(np.abs(est.mean(0) - exact) < 4 * se + 1e-6), (n, est.mean(0), exact)
        spreads[n] = est.std(0)
        # the spread is the binomial one, sqrt((1 - <Z>^2) / N), within sampling error
        np.testing.assert_allclose(spreads[n], np.sqrt(var / n), rtol=0.2)
    np.testing.assert_allclose(spreads[100] / spreads[10_000], 10.0, rtol=0.3)


def test_same_key_same_estimate_fresh_key_fresh_draw():
    f = shot_readouts(tiny_circuit(), 50)
    a, b = f(X, W, jax.random.PRNGKey(1)), f(X, W, jax.random.PRNGKey(1))
    c = f(X, W, jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.abs(np.asarray(a) * 50 - np.round(np.asarray(a) * 50)) < 1e-4)  # k/N


def test_readouts_of_one_execution_share_their_shots():
    f = shot_readouts(bell_circuit(), 7)
    est = np.asarray(f(jnp.full((64, 1), jnp.pi / 2), jnp.zeros((0,)), jax.random.PRNGKey(3)))
    np.testing.assert_allclose(est[:, 2], 1.0, atol=1e-6)   # <Z0 Z1> = 1 at any N
    np.testing.assert_allclose(est[:, 0], est[:, 1], atol=1e-6)  # Z0 = Z1 in every bitstring
    assert est[:, 0].std() > 0.1                            # and Z0 itself is random


def test_shift_rule_gradient_on_shots_is_unbiased():
    c = tiny_circuit()
    exact = compile_circuit(c, "backprop")
    gx, gw = jax.grad(lambda x, w: jnp.sum(exact(x, w)[0] * CT), argnums=(0, 1))(X, W)
    f = shot_readouts(c, 200)
    grad = jax.jit(jax.vmap(jax.grad(lambda x, w, k: jnp.sum(f(x, w, k)[0] * CT),
                                     argnums=(0, 1)), in_axes=(None, None, 0)))
    keys = jax.random.split(jax.random.PRNGKey(7), 600)
    sx, sw = grad(X, W, keys)
    for shot, ref in ((np.asarray(sx)[:, 0], np.asarray(gx)[0]), (np.asarray(sw), np.asarray(gw))):
        se = shot.std(0) / np.sqrt(shot.shape[0])
        assert np.all(se > 0)                               # the gradient is random ...
        assert np.all(np.abs(shot.mean(0) - ref) < 4.5 * se + 1e-6), (shot.mean(0), ref, se)
        assert np.all(np.abs(ref) > 0.02)                   # ... and the check is not vacuous


def test_bad_shot_counts_are_config_errors():
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ConfigError):
            check_shots(bad)
    with pytest.raises(ConfigError):
        make_q_network(ModelConfig(variant="D5D", shots=0), (4,), 2)
    with pytest.raises(ConfigError):
        make_q_network(ModelConfig(variant="mlp", shots=100), (4,), 2)
    from experiments.cartpole import parser
    for bad in ("0", "-5"):
        with pytest.raises(SystemExit) as err:   # the CLI's one line and exit 2
            parser().parse_args(["--shots", bad])
        assert err.value.code == 2
    assert parser().parse_args([]).shots is None
    assert parser().parse_args(["--shots", "1_000"]).shots == 1000


def test_minatar_cli_passes_shots_to_the_run_config(monkeypatch, tmp_path):
    """`experiments.minatar --shots N` reaches the model config with the shift rule as its
    gradient (and left out stays exact, adjoint)."""
    import sys

    import qrl.train.runner as runner
    from experiments import minatar
    from experiments._cli import guarded

    seen = []
    monkeypatch.setattr(runner, "run", lambda config, out, resume=False, **kw: seen.append(
        config) or {"finished": True})
    for argv, want in ((["--shots", "250"], 250), ([], None)):
        monkeypatch.setattr(sys, "argv", ["minatar", *argv, "--out", str(tmp_path / "m")])
        with pytest.raises(SystemExit) as done:
            guarded(minatar.main)
        assert done.value.code == 0 and seen[-1].model.shots == want
        # --diff left out: the shift rule with shots (the registry refuses adjoint there)
        assert seen[-1].model.diff == ("parameter_shift" if want else "adjoint")


def tiny_network(shots: int | None):
    c = tiny_circuit()
    fn = compile_circuit(c) if shots is None else shot_readouts(c, shots)
    module = HybridQNetwork(VectorEncoder(n_outputs=c.n_inputs), c, fn, 3, 1, "Q",
                            shots=shots is not None)
    return QNetwork(module, parse_variant("D5Q"), 3, 3, c, shots)


@pytest.mark.slow  # two network compiles: ~1/3 of this file's 58 s CPU on the loaded 2-core box
def test_network_with_shots_needs_a_key_and_exact_path_is_unchanged():
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, 4))
    exact_net, shot_net = tiny_network(None), tiny_network(10_000)
    params = exact_net.init(jax.random.PRNGKey(1), obs)
    q = exact_net.apply(params, obs)
    # the exact path: encoder -> compile_circuit, nothing else (no key taken or needed)
    angles = exact_net.module.encoder.apply({"params": params["params"]["encoder"]}, obs)
    ref = compile_circuit(tiny_circuit())(angles, params["params"]["circuit_weights"])
    np.testing.assert_allclose(q, ref, atol=1e-6)
    with pytest.raises(ValueError):
        shot_net.apply(params, obs)
    est = shot_net.apply(params, obs, jax.random.PRNGKey(2))
    assert np.abs(np.asarray(est - q)).max() < 4 * 0.01 + 1e-6   # 4 sigma at N = 10^4
    assert not np.array_equal(est, shot_net.apply(params, obs, jax.random.PRNGKey(3)))


def test_hardware_bill_by_hand():
    c = tiny_circuit()
    agent = DDQNConfig(batch_size=4, target="double", train_freq=4, learning_starts=8)
    # 2 envs, 10 vector steps: 20 transitions, an update after steps 4, 6, 8, 10
    assert updates_in_run(agent, 2, 10) == 4
    assert sum(int(updates_due(s, 2, 4, 8)) for s in range(1, 11)) == 4
    bill = hardware_bill(agent, c, 100, num_envs=2, steps=10, eval_steps=[30, 12])
    # per update: 4 samples x 3 forwards + 2 x 5 occurrences x 4 samples = 12 + 40
    assert bill["executions_per_update"] == {"forwards": 12, "shift_rule": 40, "total": 52}
    assert bill["shots_per_update"] == 5200
    # per seed: 4 updates x 52 + 20 actions + its evaluation steps
    assert bill["executions_per_seed"] == [208 + 20 + 30, 208 + 20 + 12]
    assert bill["executions_total"] == 498 and bill["shots_total"] == 49_800
    plain = hardware_bill(DDQNConfig(batch_size=4, target="dqn", train_freq=4,
                                     learning_starts=8), c, None, 2, 10, [0])
    assert plain["executions_per_update"]["forwards"] == 8 and plain["shots_total"] is None
    assert hardware_bill(agent, None, None, 2, 10, [0])["executions_total"] == 0


@pytest.mark.parametrize("arch", ["paper", pytest.param("released", marks=pytest.mark.slow)])
def test_shift_rule_on_exact_counts_is_the_exact_gradient(monkeypatch, arch):
    """With the draw replaced by its expectation (counts = N p), the shifted circuits'
    readouts are exact, so the shift rule must give jax.grad of the statevector readouts to
    float precision: for inputs and weights, at every sample of a batch (the suffix sweep
    of the input-dependent gates and the weight-only tail's shared suffixes both checked)."""
    import qrl.quantum.engines.shots as shots
    from qrl.quantum import build_circuit

    monkeypatch.setattr(shots, "sample_counts", lambda key, probs, n: probs * n)
    c = build_circuit(arch, 4, 3, "D")
    x = jax.random.uniform(jax.random.PRNGKey(0), (3, c.n_inputs), minval=-2.0, maxval=2.0)
    w = jax.random.uniform(jax.random.PRNGKey(1), (c.n_weights,), minval=-2.0, maxval=2.0)
    ct = jax.random.normal(jax.random.PRNGKey(2), (3, len(c.readouts)))
    exact = compile_circuit(c, "backprop")
    f = shot_readouts(c, 64)
    ref = jax.jit(jax.grad(lambda x, w: jnp.sum(exact(x, w) * ct), argnums=(0, 1)))(x, w)
    got = jax.jit(jax.grad(lambda x, w: jnp.sum(f(x, w, jax.random.PRNGKey(3)) * ct),
                           argnums=(0, 1)))(x, w)  # both jitted: eagerly each op compiles alone
    for g, r in zip(got, ref, strict=True):
        assert np.abs(np.asarray(r)).max() > 0.05            # not vacuous
        np.testing.assert_allclose(g, r, atol=2e-5)

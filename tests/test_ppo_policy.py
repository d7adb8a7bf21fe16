"""PPO's actor and critic (qrl/agents/ppo/policy.py) against independent computations: Cirq
for the circuits, numpy for the Dense layers and the softmax."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_pqc import cirq_pqc
from test_reuploading import cirq_reuploading

from qrl.agents.ppo import make_actor_critic
from qrl.agents.ppo.rules import log_prob
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig


def random_params(ac, obs_size, seed):
    """Every parameter drawn at random (so no scale or temperature is a silent 1)."""
    params = ac.init(jax.random.PRNGKey(seed), jnp.zeros((1, obs_size)))
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda p: jnp.asarray(rng.uniform(-1.5, 1.5, p.shape), p.dtype),
                        params)


def log_softmax(x):
    z = x - x.max(-1, keepdims=True)
    return z - np.log(np.exp(z).sum(-1, keepdims=True))


def numpy_dense(tree, x, names):
    """Dense layers `names` of a flax tree, relu between them, linear last (float64)."""
    for k, name in enumerate(names):
        x = x @ np.asarray(tree[name]["kernel"], np.float64) + np.asarray(tree[name]["bias"])
        if k < len(names) - 1:
            x = np.maximum(x, 0.0)
    return x


def check_log_probs(ac, params, obs, want_logits):
    """The actor's log pi(a|s) for every action equals numpy's log-softmax of want_logits."""
    logits, _ = ac.apply(params, jnp.asarray(obs))
    want = log_softmax(want_logits)
    for a in range(want.shape[1]):
        got = jax.vmap(log_prob, in_axes=(0, None))(logits, a)
        np.testing.assert_allclose(np.asarray(got), want[:, a], atol=2e-4)


@pytest.mark.parametrize("beta", [False, True])
def test_pqc_actor_and_critic_match_cirq(beta):
    """logits_a = beta o_a <Z_a> and V = o_v <Z_0> of a second circuit, the <Z> from Cirq on
    lambda[l, i] arctan(s_i). Planted: the critic reading the actor's circuit; beta left out;
    the critic's output scale left out."""
    ac = make_actor_critic(ModelConfig(variant="pqc", arch="pqc", layers=2, engine="pairs"),
                           (4,), 2, inverse_temperature=beta)
    params = random_params(ac, 4, seed=3 + beta)
    obs = np.random.default_rng(0).normal(0, 1.5, (3, 4))
    logits, value = (np.asarray(x) for x in ac.apply(params, jnp.asarray(obs, jnp.float32)))
    assert logits.shape == (3, 2) and value.shape == (3,)
    b = float(params["beta"]) if beta else 1.0
    want_logits, want_v = np.zeros((3, 2)), np.zeros(3)
    for k, part in enumerate(("actor", "critic")):
        p = jax.tree.map(np.asarray, params[part]["params"])
        lam = p["input_scale"].astype(np.float64).reshape(2, 4)
        w = p["circuit_weights"].astype(np.float64).reshape(2, 8)
        for i in range(3):
            z = cirq_pqc(lam * np.arctan(obs[i])[None, :], w, 2 - k)
            if part == "actor":
                want_logits[i] = b * p["output_scale"] * z
            else:
                want_v[i] = p["output_scale"][0] * z[0]
    np.testing.assert_allclose(logits, want_logits, atol=2e-4)
    np.testing.assert_allclose(value, want_v, atol=2e-4)
    check_log_probs(ac, params, obs.astype(np.float32), want_logits)


def test_reupload_actor_and_critic_match_numpy_and_cirq():
    """The re-uploading hybrid (D4D, 2 layers): Dense(16, relu), Dense(16, relu), Dense(8)
    angles, the circuit in Cirq, Dense(2) logits / Dense(1) value on its four <Z_i>."""
    ac = make_actor_critic(ModelConfig(variant="D4D", arch="reupload", layers=2,
                                       engine="pairs"), (4,), 2)
    params = random_params(ac, 4, seed=7)
    obs = np.random.default_rng(1).normal(0, 1.0, (2, 4))
    logits, value = (np.asarray(x) for x in ac.apply(params, jnp.asarray(obs, jnp.float32)))
    for part, got in (("actor", logits), ("critic", value[:, None])):
        p = jax.tree.map(np.asarray, params[part]["params"])
        x = numpy_dense(p["encoder"]["trunk"], obs, ("Dense_0", "Dense_1", "Dense_2"))
        t = p["circuit_weights"].astype(np.float64).reshape(3, 4, 3)
        z = np.stack([cirq_reuploading(x[i].reshape(2, 4), t)[1] for i in range(2)])
        want = numpy_dense(p, z, ("head",))
        np.testing.assert_allclose(got, want, atol=3e-4)
        if part == "actor":
            check_log_probs(ac, params, obs.astype(np.float32), want)


@pytest.mark.parametrize("variant,hidden", [("mlp", 64), ("mlp-small", 16)])
def test_classical_actor_and_critic_match_numpy(variant, hidden):
    """Dense(h, relu), Dense(h, relu), Dense(A) logits; a separate net with Dense(1) value."""
    ac = make_actor_critic(ModelConfig(variant=variant), (4,), 3)
    params = random_params(ac, 4, seed=1)
    assert params["actor"]["params"]["Dense_0"]["kernel"].shape == (4, hidden)
    obs = np.random.default_rng(2).normal(size=(5, 4))
    logits, value = (np.asarray(x) for x in ac.apply(params, jnp.asarray(obs, jnp.float32)))
    names = ("Dense_0", "Dense_1", "Dense_2")
    want = numpy_dense(params["actor"]["params"], obs, names)
    np.testing.assert_allclose(logits, want, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(value, numpy_dense(params["critic"]["params"], obs, names)[:, 0],
                               rtol=1e-4, atol=1e-4)
    check_log_probs(ac, params, obs.astype(np.float32), want)


def test_classical_critic_beside_a_circuit_actor_and_refusals():
    """critic_variant puts another network behind V; shots are refused in one line."""
    ac = make_actor_critic(ModelConfig(variant="pqc", arch="pqc", engine="pairs"), (4,), 2,
                           critic_variant="mlp-small")
    params = ac.init(jax.random.PRNGKey(0), jnp.zeros((1, 4)))
    assert "circuit_weights" in params["actor"]["params"]
    assert "Dense_0" in params["critic"]["params"]
    with pytest.raises(ConfigError, match="shots"):
        make_actor_critic(ModelConfig(variant="pqc", arch="pqc", shots=100), (4,), 2)

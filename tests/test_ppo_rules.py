"""PPO's rules and loss against hand-computed numbers (qrl/agents/ppo/rules.py, update.py).

Planted mistakes each test was seen to catch are named in its docstring."""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents.ppo import PPOConfig, ppo_loss
from qrl.agents.ppo.rollout import Batch, Rollout, advantages, minibatches
from qrl.agents.ppo.rules import (
    approx_kl,
    clip_fraction,
    clipped_policy_loss,
    clipped_value_loss,
    entropy,
    gae,
    log_prob,
)
from qrl.errors import ConfigError


def test_gae_by_hand_stops_at_a_terminal():
    """gamma 0.9, lambda 0.8; the episode ends with step 1:
    A2 = 3 + 0.9*2 - 1.5 = 3.3; A1 = 2 - 1 = 1 (no bootstrap, no trace);
    A0 = (1 + 0.9*1 - 0.5) + 0.72*1 = 2.12. Planted: bootstrapping through the terminal
    (no (1 - d) in delta); the trace carried through it."""
    adv = gae(jnp.array([1.0, 2.0, 3.0]), jnp.array([0.5, 1.0, 1.5]),
              jnp.array([False, True, False]), jnp.float32(2.0), 0.9, 0.8)
    np.testing.assert_allclose(adv, [2.12, 1.0, 3.3], rtol=1e-6)


def test_gae_is_the_discounted_sum_of_td_errors():
    """A_t = sum_l (gamma lam)^l delta_{t+l} within the episode, written out directly."""
    rng = np.random.default_rng(0)
    T, gamma, lam = 9, 0.97, 0.9
    r, v = rng.normal(size=T), rng.normal(size=T)
    d = np.zeros(T, bool)
    d[[3, 4]] = True
    last = 0.7
    nxt = np.append(v[1:], last)
    delta = r + gamma * nxt * (1 - d) - v
    want = np.zeros(T)
    for t in range(T):
        for k in range(t, T):
            want[t] += (gamma * lam) ** (k - t) * delta[k]
            if d[k]:
                break
    got = gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(d), jnp.asarray(last), gamma, lam)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_rollout_advantages_run_down_each_env():
    """advantages() is gae per env column ([T, E]), targets = advantages + values."""
    rng = np.random.default_rng(1)
    r, v = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    d = rng.random((5, 3)) < 0.3
    last = rng.normal(size=3)
    ro = Rollout(jnp.zeros((5, 3, 1)), jnp.zeros((5, 3), jnp.int32), jnp.zeros((5, 3)),
                 jnp.asarray(v), jnp.asarray(r), jnp.asarray(d))
    adv, target = advantages(ro, jnp.asarray(last), 0.99, 0.95)
    for e in range(3):
        col = gae(jnp.asarray(r[:, e]), jnp.asarray(v[:, e]), jnp.asarray(d[:, e]),
                  jnp.asarray(last[e]), 0.99, 0.95)
        np.testing.assert_allclose(adv[:, e], col, rtol=1e-6)
    np.testing.assert_allclose(target, np.asarray(adv) + v, rtol=1e-6)


RATIOS = np.array([1.5, 0.5, 1.1, 0.7])
ADV = np.array([1.0, 1.0, -2.0, -1.0])


def test_clipped_policy_loss_and_its_gradient_by_hand():
    """eps 0.2: min(rA, clip(r)A) = 1.2, 0.5, -2.2, -0.8 -> loss -mean = 0.325; the gradient
    in log pi_new is -r A / 4 where the ratio term is the min, else 0: 0, -0.125, 0.55, 0.
    Planted: the advantage's sign flipped; the ratio new over new; max for min."""
    old = jnp.asarray(np.log([0.2, 0.4, 0.3, 0.5]))
    new = old + jnp.log(RATIOS)
    assert float(clipped_policy_loss(new, old, jnp.asarray(ADV), 0.2)) == pytest.approx(0.325,
                                                                                      abs=1e-6)
    grad = jax.grad(clipped_policy_loss)(new, old, jnp.asarray(ADV), 0.2)
    np.testing.assert_allclose(grad, [0.0, -0.125, 0.55, 0.0], atol=1e-6)


def test_clipped_value_loss_by_hand():
    """V = 1, 2, 0; V_old = 0.5, 2.5, 0; G = 2, 1, 1; eps 0.2: unclipped squares 1, 1, 1;
    clipped predictions 0.7, 2.3, 0 -> squares 1.69, 1.69, 1; 0.5 mean(max) = 0.73;
    unclipped 0.5. Planted: min for max; the clip around 0 instead of V_old."""
    v, old, g = jnp.array([1.0, 2.0, 0.0]), jnp.array([0.5, 2.5, 0.0]), jnp.array([2.0, 1, 1])
    assert float(clipped_value_loss(v, old, g, 0.2)) == pytest.approx(0.73, abs=1e-6)
    assert float(clipped_value_loss(v, old, g, None)) == pytest.approx(0.5, abs=1e-6)


def test_entropy_log_prob_kl_and_clip_fraction_by_hand():
    """Entropy and log-probabilities of softmax([1, 2, 0.5]) in numpy; ratios 1.5, 0.5,
    1.1, 0.7 at eps 0.2: 3 of 4 outside; KL estimate mean(r - 1 - log r). Planted: the
    entropy's sign."""
    logits = np.array([1.0, 2.0, 0.5])
    p = np.exp(logits) / np.exp(logits).sum()
    assert float(entropy(jnp.asarray(logits))) == pytest.approx(-(p * np.log(p)).sum(), 1e-6)
    assert float(log_prob(jnp.asarray(logits), 1)) == pytest.approx(np.log(p[1]), 1e-6)
    old = jnp.zeros(4)
    new = jnp.log(jnp.asarray(RATIOS))
    assert float(clip_fraction(new, old, 0.2)) == 0.75
    want = np.mean(RATIOS - 1 - np.log(RATIOS))
    assert float(approx_kl(new, old)) == pytest.approx(want, rel=1e-5)


def linear_ac():
    """A linear actor and critic: logits = obs @ W, V = obs @ v."""
    return SimpleNamespace(apply=lambda p, obs: (obs @ p["W"], obs @ p["v"]))


def numpy_ppo_loss(params, b, cfg, normalize=True):
    """The PPO minibatch loss written out in numpy (float64)."""
    logits = b["obs"] @ params["W"]
    v = b["obs"] @ params["v"]
    z = logits - logits.max(1, keepdims=True)
    logp_all = z - np.log(np.exp(z).sum(1, keepdims=True))
    logp = logp_all[np.arange(len(b["action"])), b["action"]]
    adv = b["advantage"]
    if normalize:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    r = np.exp(logp - b["log_prob"])
    pl = -np.minimum(r * adv, np.clip(r, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv).mean()
    vc = b["value"] + np.clip(v - b["value"], -cfg.clip_value, cfg.clip_value)
    vl = 0.5 * np.maximum((v - b["target"]) ** 2, (vc - b["target"]) ** 2).mean()
    ent = -(np.exp(logp_all) * logp_all).sum(1).mean()
    return pl + cfg.vf_coef * vl - cfg.ent_coef * ent, pl, vl, ent


def toy_batch(seed=0, B=16, d=3, A=3):
    rng = np.random.default_rng(seed)
    params = {"W": rng.normal(size=(d, A)), "v": rng.normal(size=d)}
    b = {"obs": rng.normal(size=(B, d)), "action": rng.integers(0, A, B),
         "log_prob": np.log(rng.uniform(0.1, 0.6, B)), "value": rng.normal(size=B),
         "advantage": rng.normal(3.0, 5.0, B), "target": rng.normal(size=B)}
    return params, b


@pytest.mark.parametrize("normalize", [True, False])
def test_ppo_loss_matches_numpy(normalize):
    """The whole minibatch loss, its parts and their signs, with advantages of mean 3 and
    std 5 (so normalisation matters), old log-probabilities from another policy (so the
    ratio is not 1), and ent_coef 0.3 (so the entropy's sign shows). Planted: no advantage
    normalisation; the ratio new over new; + ent_coef entropy; the advantage's sign."""
    cfg = PPOConfig(ent_coef=0.3, normalize_advantages=normalize)
    params, b = toy_batch()
    jb = Batch(*(jnp.asarray(b[k], jnp.float32 if k != "action" else jnp.int32)
                 for k in ("obs", "action", "log_prob", "value", "advantage", "target")))
    jp = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), params)
    total, m = ppo_loss(jp, linear_ac(), jb, cfg)
    want, pl, vl, ent = numpy_ppo_loss(params, b, cfg, normalize)
    assert float(total) == pytest.approx(want, rel=1e-4, abs=1e-5)
    assert float(m["policy_loss"]) == pytest.approx(pl, rel=1e-4, abs=1e-5)
    assert float(m["value_loss"]) == pytest.approx(vl, rel=1e-4)
    assert float(m["entropy"]) == pytest.approx(ent, rel=1e-4)


def test_minibatches_are_a_permutation():
    """Every transition lands in exactly one minibatch, fields kept together."""
    B = 12
    batch = Batch(jnp.arange(B * 2.0).reshape(B, 2), jnp.arange(B), jnp.arange(B) * 1.0,
                  jnp.arange(B) * 2.0, jnp.arange(B) * 3.0, jnp.arange(B) * 4.0)
    mb = minibatches(batch, jax.random.PRNGKey(3), 4)
    assert mb.action.shape == (4, 3) and mb.obs.shape == (4, 3, 2)
    a = np.asarray(mb.action).ravel()
    assert sorted(a) == list(range(B)) and not np.array_equal(a, np.arange(B))
    np.testing.assert_array_equal(np.asarray(mb.target).ravel(), 4.0 * a)
    np.testing.assert_array_equal(np.asarray(mb.obs)[..., 1].ravel(), 2.0 * a + 1)


def test_config_refusals_are_one_line():
    with pytest.raises(ConfigError, match="must divide"):
        PPOConfig(num_envs=3, num_steps=5, num_minibatches=4)
    with pytest.raises(ConfigError, match="less than one rollout"):
        PPOConfig(total_timesteps=100)
    with pytest.raises(ConfigError, match="clip_value"):
        PPOConfig(clip_value=0.0)
    assert PPOConfig().num_updates == 976 and PPOConfig().minibatch_size == 128

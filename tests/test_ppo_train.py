"""PPO's update and whole-loop training (qrl/agents/ppo/update.py, train.py): the update moves
the policy the way the advantages say, truncations bootstrap from the true last observation,
the rate anneals, a vmapped lr axis is the runs one by one, and (slow) the classical mlp
solves CartPole-v1 within PureJaxRL's budget."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents.ppo import PPOConfig, Rollout, make_actor_critic, make_train, make_update
from qrl.agents.ppo.rules import entropy, log_prob
from qrl.agents.ppo.train import make_collect
from qrl.agents.ppo.update import init_state
from qrl.envs.jax_envs import make_jax_env
from qrl.models.qnetwork import ModelConfig

BANDIT = PPOConfig(num_envs=4, num_steps=8, num_minibatches=2, update_epochs=4,
                   total_timesteps=32, lr=1e-2, anneal_lr=False)


def bandit_rollout(ac, params, rewarded):
    """One-step episodes from fixed observations: action 0 and 1 alternate; the action
    `rewarded` gets reward 1, the other 0 (rewarded None: every reward 0)."""
    obs = jnp.tile(jnp.asarray(np.random.default_rng(0).normal(size=(1, 4, 3)), jnp.float32),
                   (8, 1, 1))
    action = (jnp.arange(32).reshape(8, 4) % 2).astype(jnp.int32)
    logits, value = ac.apply(params, obs)
    lp = jax.vmap(jax.vmap(log_prob))(logits, action)
    if rewarded is None:  # and V_old = 0: every advantage is 0
        reward, value = jnp.zeros((8, 4)), jnp.zeros((8, 4))
    else:
        reward = (action == rewarded).astype(jnp.float32)
    return Rollout(obs, action, lp, value, reward, jnp.ones((8, 4), bool)), obs


@pytest.mark.parametrize("rewarded", [0, 1])
def test_update_raises_the_probability_of_the_rewarded_action(rewarded):
    """After one PPO round, pi(rewarded | s) has risen on every observation. Planted: the
    advantage's sign (in the loss). (A ratio exp(new - stop_gradient(new)) still rises: it
    is the plain policy gradient; test_ppo_rules's hand-computed losses catch it.)"""
    ac = make_actor_critic(ModelConfig(variant="mlp-small"), (3,), 2)
    cfg = BANDIT.__class__(**{**BANDIT.__dict__, "ent_coef": 0.0})
    params = ac.init(jax.random.PRNGKey(1), jnp.zeros((1, 3)))
    rollout, obs = bandit_rollout(ac, params, rewarded)
    state, metrics = jax.jit(make_update(ac, cfg))(init_state(params, cfg), rollout,
                                                   jnp.zeros(4), jax.random.PRNGKey(2))
    before = jax.nn.softmax(ac.logits(params, obs[0]))[:, rewarded]
    after = jax.nn.softmax(ac.logits(state.params, obs[0]))[:, rewarded]
    assert np.all(np.asarray(after) > np.asarray(before) + 1e-3), (before, after)
    assert int(state.rounds) == 1 and float(metrics["approx_kl"]) > 0


def test_entropy_bonus_raises_the_entropy():
    """With every advantage 0 and ent_coef 0.5, a round raises a skewed policy's entropy on
    every observation. Planted: the entropy bonus's sign."""
    ac = make_actor_critic(ModelConfig(variant="mlp-small"), (3,), 2)
    cfg = BANDIT.__class__(**{**BANDIT.__dict__, "ent_coef": 0.5})
    params = ac.init(jax.random.PRNGKey(4), jnp.zeros((1, 3)))
    params["actor"]["params"]["Dense_2"]["bias"] = jnp.array([2.0, -2.0])
    rollout, obs = bandit_rollout(ac, params, None)
    state, _ = jax.jit(make_update(ac, cfg))(init_state(params, cfg), rollout, jnp.zeros(4),
                                             jax.random.PRNGKey(2))
    h = lambda p: np.asarray(jax.vmap(entropy)(ac.logits(p, obs[0])))  # noqa: E731
    assert np.all(h(state.params) > h(params) + 1e-4)


def cartpole_state(obs, time_step):
    from gymnax.environments.classic_control.cartpole import EnvState
    x, x_dot, theta, theta_dot = (jnp.float32(v) for v in obs)
    return EnvState(x=x, x_dot=x_dot, theta=theta, theta_dot=theta_dot,
                    time=jnp.int32(time_step))


@pytest.mark.parametrize("bootstrap", [True, False])
def test_truncation_bootstraps_from_the_true_last_observation(bootstrap):
    """CartPole capped at 4 steps (the pole cannot fall that soon): every 4th step ends by
    truncation; its reward is 1 + gamma V(s_4), with s_4 stepped again here by gymnax from
    (s_3, a_3), and its done is set; other rewards are 1. bootstrap False: 1 everywhere
    (PureJaxRL). Planted: bootstrapping from the reset observation."""
    cfg = PPOConfig(num_envs=2, num_steps=8, num_minibatches=1, total_timesteps=16,
                    bootstrap_truncated=bootstrap)
    env, env_params = make_jax_env("CartPole-v1", 4)
    train = make_train(cfg, "CartPole-v1", ModelConfig(variant="mlp-small"),
                       max_episode_steps=4)
    ac = train.actor_critic
    s = train.init(jax.random.PRNGKey(0))
    _, got = jax.jit(make_collect(ac, env, env_params, cfg))(s)
    ro = jax.tree.map(np.asarray, got.rollout)
    done = np.zeros((8, 2), bool)
    done[3::4] = True
    np.testing.assert_array_equal(ro.done, done)
    np.testing.assert_array_equal(ro.reward[~done], 1.0)
    for t, e in zip(*np.nonzero(done), strict=True):
        want = 1.0
        if bootstrap:
            last = env.env.step_env(jax.random.PRNGKey(0), cartpole_state(ro.obs[t, e], 3),
                                    jnp.int32(ro.action[t, e]), env_params)[0]
            want += cfg.gamma * float(ac.value(s.learner.params, last[None])[0])
        assert ro.reward[t, e] == pytest.approx(want, rel=1e-5)


def test_lr_anneals_and_an_lr_axis_is_the_runs_one_by_one():
    """lr of round k is lr (1 - k / rounds); vmapped over (keys, lrs), a row is the run of
    its key and rate whatever its neighbour (the pairs swapped give the rows swapped)."""
    cfg = PPOConfig(num_envs=2, num_steps=8, num_minibatches=2, update_epochs=2,
                    total_timesteps=48)
    train = make_train(cfg, "CartPole-v1", ModelConfig(variant="mlp-small"))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    lrs = jnp.array([1e-3, 3e-2])
    run = jax.jit(jax.vmap(train))
    both = run(keys, lrs)
    m = jax.tree.map(np.asarray, both["metrics"])
    np.testing.assert_allclose(m["lr"], np.asarray(lrs)[:, None] * [1.0, 2 / 3, 1 / 3],
                               rtol=1e-6)
    for name in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac"):
        assert m[name].shape == (2, 3) and np.all(np.isfinite(m[name]))
    swapped = run(keys[::-1], lrs[::-1])  # the same program: rows must not mix
    for a, b in zip(jax.tree.leaves(swapped["state"].learner.params),
                    jax.tree.leaves(both["state"].learner.params), strict=True):
        np.testing.assert_allclose(np.asarray(a)[0], np.asarray(b)[1], rtol=2e-4, atol=1e-6)
    moved = [np.abs(np.asarray(b)[1] - np.asarray(b)[0]).max()
             for b in jax.tree.leaves(both["state"].learner.params)]
    assert max(moved) > 0


def test_circuit_actor_and_critic_train():
    """One round of the pqc actor and critic (and Jerbi's beta) on CartPole: every
    parameter group moves, the metrics are finite."""
    cfg = PPOConfig(num_envs=2, num_steps=8, num_minibatches=2, update_epochs=1,
                    total_timesteps=16)
    train = make_train(cfg, "CartPole-v1", ModelConfig(variant="pqc", arch="pqc", layers=1,
                                                       engine="pairs"),
                       inverse_temperature=True)
    key = jax.random.PRNGKey(0)
    start = train.init(key).learner.params
    out = jax.jit(train)(key)
    for name, value in out["metrics"].items():
        assert value.shape == (1,) and (name == "episode_return" or np.isfinite(value).all())
    for path, a, b in zip(jax.tree_util.tree_leaves_with_path(start), jax.tree.leaves(start),
                          jax.tree.leaves(out["state"].learner.params), strict=True):
        assert np.abs(np.asarray(a) - np.asarray(b)).max() > 0, path[0]


def solved_return(metrics, rounds=20):
    """The mean return of the episodes finished in the last `rounds` rounds (per seed)."""
    ret = np.nan_to_num(np.asarray(metrics["episode_return"])[..., -rounds:])
    n = np.asarray(metrics["episodes"])[..., -rounds:]
    return (ret * n).sum(-1) / np.maximum(n.sum(-1), 1)


@pytest.mark.slow
def test_mlp_ppo_solves_cartpole_within_purejaxrls_budget():
    """PureJaxRL's CartPole config (5e5 steps, 4 envs x 128 steps, 4 epochs x 4 minibatches,
    lr 2.5e-4 annealed): the mlp's episodes of the last 20 rounds average >= 475."""
    train = make_train(PPOConfig(), "CartPole-v1", ModelConfig(variant="mlp"))
    start = time.perf_counter()
    out = jax.block_until_ready(jax.jit(train)(jax.random.PRNGKey(0)))
    print(f"mlp PPO CartPole-v1: {time.perf_counter() - start:.0f} s with compile")
    assert solved_return(out["metrics"]) >= 475


def test_group_lrs_scale_each_groups_step():
    """CleanQRL's rates per group on the pqc actor and critic: Adam's first step is about
    lr per parameter, so each group moves by its own rate (base lr 1e-4; input scales 3e-4,
    weights 1e-3, output scales 1e-2). Planted: the scale groups not split off."""
    ac = make_actor_critic(ModelConfig(variant="pqc", arch="pqc", layers=1, engine="pairs"),
                           (4,), 2)
    cfg = PPOConfig(num_envs=4, num_steps=8, num_minibatches=1, update_epochs=1,
                    total_timesteps=32, lr=1e-4, anneal_lr=False, max_grad_norm=None,
                    group_lrs=(("input_scale", 3e-4), ("circuit", 1e-3),
                               ("output_scale", 1e-2)))
    params = ac.init(jax.random.PRNGKey(1), jnp.zeros((1, 4)))
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(8, 4, 4)), jnp.float32)
    action = (jnp.arange(32).reshape(8, 4) % 2).astype(jnp.int32)
    logits, value = ac.apply(params, obs)
    lp = jax.vmap(jax.vmap(log_prob))(logits, action)
    rollout = Rollout(obs, action, lp, value, (action == 1).astype(jnp.float32),
                      jnp.ones((8, 4), bool))
    state, _ = jax.jit(make_update(ac, cfg))(init_state(params, cfg), rollout, jnp.zeros(4),
                                             jax.random.PRNGKey(2))
    for part in ("actor", "critic"):
        step = {k: np.abs(np.asarray(state.params[part]["params"][k])
                          - np.asarray(params[part]["params"][k])).max()
                for k in ("input_scale", "circuit_weights", "output_scale")}
        for k, rate in (("input_scale", 3e-4), ("circuit_weights", 1e-3),
                        ("output_scale", 1e-2)):
            assert rate * 0.5 < step[k] <= rate * 1.01, (part, step)

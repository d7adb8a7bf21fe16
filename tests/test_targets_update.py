"""Tests for Double DQN targets, losses, the config, the optimizer and the update."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qrl.agents import DDQNConfig, Transition, init_train_state, make_optimizer, make_update
from qrl.agents.targets import double_q_target, dqn_target, td_loss
from qrl.agents.update import make_lr_schedule

# --- targets ---------------------------------------------------------------------------------


def test_double_vs_plain_target_hand_numbers():
    online = jnp.array([1.0, 3.0, 2.0])  # online picks action 1
    target = jnp.array([5.0, 0.5, 4.0])  # target would pick action 0
    assert float(double_q_target(online, target, 1.0, False, 0.9)) == pytest.approx(1.45)
    assert float(dqn_target(target, 1.0, False, 0.9)) == pytest.approx(5.5)
    # when both networks agree on the argmax the targets coincide
    agree = jnp.array([6.0, 0.5, 4.0])
    assert float(double_q_target(agree, target, 1.0, False, 0.9)) == pytest.approx(5.5)


def test_terminated_does_not_bootstrap():
    online, target = jnp.array([1.0, 3.0]), jnp.array([5.0, 7.0])
    assert float(double_q_target(online, target, 2.0, True, 0.99)) == pytest.approx(2.0)
    assert float(dqn_target(target, 2.0, True, 0.99)) == pytest.approx(2.0)


def test_batched_targets_match_numpy():
    rng = np.random.default_rng(0)
    on, tg = rng.normal(size=(6, 4)), rng.normal(size=(6, 4))
    r, d = rng.normal(size=6), np.array([0, 1, 0, 0, 1, 0], bool)
    got = jax.vmap(double_q_target, (0, 0, 0, 0, None))(on, tg, r, d, 0.9)
    want = r + 0.9 * (1 - d) * tg[np.arange(6), on.argmax(1)]
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5)
    got = jax.vmap(dqn_target, (0, 0, 0, None))(tg, r, d, 0.9)
    np.testing.assert_allclose(np.asarray(got), r + 0.9 * (1 - d) * tg.max(1), rtol=1e-5)


def test_td_loss_values_and_no_gradient_through_target():
    q = jnp.array([1.0, 2.0, 3.0])
    assert float(td_loss(q, 2, 0.5, "mse")) == pytest.approx(6.25)
    assert float(td_loss(q, 2, 0.5, "huber")) == pytest.approx(2.0)
    assert float(td_loss(q, 2, 2.7, "huber")) == pytest.approx(0.045, rel=1e-4)
    assert float(jax.grad(lambda y: td_loss(q, 2, y))(0.5)) == 0.0
    np.testing.assert_allclose(jax.grad(lambda x: td_loss(x, 2, 0.5))(q), [0, 0, 5.0])
    with pytest.raises(ValueError, match="mse"):
        td_loss(q, 0, 0.0, "l1")


# --- config ----------------------------------------------------------------------------------


def test_config_defaults_released_and_static():
    paper, released = DDQNConfig(), DDQNConfig.released()
    assert (paper.gamma, paper.batch_size, paper.buffer_size) == (0.99, 32, 1_000_000)
    assert (paper.target, paper.learning_rate, paper.lr_end, paper.lr_schedule) == (
        "double", 1e-3, 1e-4, "linear")
    assert (paper.epsilon_schedule, paper.epsilon_decay, paper.epsilon_end) == (
        "multiplicative", 0.99, 0.01)
    assert (released.target, released.learning_rate, released.lr_schedule) == (
        "dqn", 3e-4, "constant")
    assert (released.epsilon_schedule, released.epsilon_end, released.epsilon_duration) == (
        "linear", 0.02, 500_000)
    assert (released.target_update, released.tau, released.target_period) == (
        "soft+hard", 0.001, 10_000)
    assert DDQNConfig.released(gamma=0.9).gamma == 0.9
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.gamma = 0.5
    assert hash(paper) == hash(DDQNConfig()) and paper != released
    f = jax.jit(lambda x, c: x * c.gamma, static_argnums=1)
    assert float(f(2.0, paper)) == pytest.approx(1.98)
    with pytest.raises(ValueError, match="target"):
        DDQNConfig(target="triple")
    with pytest.raises(ValueError, match="tau"):
        DDQNConfig(tau=0.0)


# --- optimizer and update --------------------------------------------------------------------

OBS, ACTIONS = 3, 2


def q_apply(params, obs):
    return obs @ params["w"] + params["b"]


@jax.jit
def _params(key):
    return {"w": jax.random.normal(key, (OBS, ACTIONS)), "b": jnp.zeros(ACTIONS)}


@functools.partial(jax.jit, static_argnums=1)
def _batch(key, size=8):
    k1, k2, k3, k4, k5 = jax.random.split(key, 5)
    return Transition(
        obs=jax.random.normal(k1, (size, OBS)),
        action=jax.random.randint(k2, (size,), 0, ACTIONS),
        reward=jax.random.normal(k3, (size,)),
        next_obs=jax.random.normal(k4, (size, OBS)),
        terminated=jax.random.bernoulli(k5, 0.3, (size,)),
        truncated=jnp.zeros(size, bool),
    )


def _close(a, b):
    return all(np.allclose(x, y, atol=1e-6) for x, y in zip(
        jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True))


def test_lr_schedule_endpoints():
    sched = make_lr_schedule(DDQNConfig(), frames_per_update=16)
    end = 10_000_000 // 16
    assert float(sched(0)) == pytest.approx(1e-3)
    assert float(sched(end // 2)) == pytest.approx(5.5e-4, rel=1e-4)
    assert float(sched(end)) == pytest.approx(1e-4)
    assert float(sched(10 * end)) == pytest.approx(1e-4)
    assert DDQNConfig().frames_per_update() == 16
    const = make_lr_schedule(DDQNConfig.released(), 16)
    assert float(const(0)) == float(const(10**7)) == pytest.approx(3e-4)


def test_update_loss_matches_reference_and_reports_lr():
    for target in ("double", "dqn"):
        config = DDQNConfig(target=target, gamma=0.9)
        opt = make_optimizer(config, frames_per_update=10_000_000 // 4)  # lr ends at update 4
        update = jax.jit(make_update(q_apply, opt, config))
        p = _params(jax.random.key(0))
        batch = _batch(jax.random.key(1))
        state, metrics = update(init_train_state(p, opt), batch)
        w, b = np.asarray(p["w"]), np.asarray(p["b"])
        q = np.asarray(batch.obs) @ w + b
        qn = np.asarray(batch.next_obs) @ w + b  # target = online at the start
        a_next = qn.argmax(1)
        boot = qn[np.arange(8), a_next] if target == "double" else qn.max(1)
        y = np.asarray(batch.reward) + 0.9 * (1 - np.asarray(batch.terminated)) * boot
        q_taken = q[np.arange(8), np.asarray(batch.action)]
        assert float(metrics["loss"]) == pytest.approx(np.mean((q_taken - y) ** 2), rel=1e-5)
        assert float(metrics["q_mean"]) == pytest.approx(q_taken.mean(), rel=1e-5, abs=1e-6)
        assert float(metrics["lr"]) == pytest.approx(1e-3)
        assert float(metrics["grad_norm"]) > 0
        assert int(state.step) == 1
        for _ in range(4):
            state, metrics = update(state, batch)
        assert float(metrics["lr"]) == pytest.approx(1e-4)


@pytest.mark.parametrize("target", ["double", "dqn"])
def test_truncated_bootstraps_in_update(target):
    config = DDQNConfig(target=target, gamma=0.5)
    opt = make_optimizer(config)
    update = make_update(lambda p, o: o * p, opt, config)  # q = obs * scalar
    one = jnp.ones((1, 2))
    batch = Transition(obs=one, action=jnp.zeros(1, jnp.int32), reward=jnp.ones(1),
                       next_obs=one * jnp.array([2.0, 4.0]), terminated=jnp.array([False]),
                       truncated=jnp.array([True]))
    _, metrics = update(init_train_state(jnp.array(1.0), opt), batch)
    assert float(metrics["target_mean"]) == pytest.approx(1.0 + 0.5 * 4.0)
    _, metrics = update(init_train_state(jnp.array(1.0), opt),
                        batch.replace(terminated=jnp.array([True])))
    assert float(metrics["target_mean"]) == pytest.approx(1.0)


def _seeded(seeds):
    """An update function and `seeds` seeds' parameters, train states and batches."""
    config = DDQNConfig(target_period=5)
    opt = make_optimizer(config)
    update = make_update(q_apply, opt, config)
    params = jax.vmap(_params)(jax.random.split(jax.random.key(0), seeds))
    batches = jax.vmap(_batch)(jax.random.split(jax.random.key(1), seeds))
    return update, params, jax.vmap(init_train_state, (0, None))(params, opt), batches


def test_vmapped_update_over_seeds():
    seeds = 3
    update, params, states, batches = _seeded(seeds)
    new, metrics = jax.jit(jax.vmap(update))(states, batches)
    assert metrics["loss"].shape == (seeds,)
    w0, w1 = np.asarray(params["w"]), np.asarray(new.params["w"])
    delta = w1 - w0
    assert all(np.abs(delta[s]).max() > 0 for s in range(seeds))  # every seed learned
    assert not np.allclose(delta[0], delta[1]) and not np.allclose(delta[1], delta[2])
    single = jax.jit(update)
    for s in range(seeds):  # and each seed is exactly its own unbatched update
        pick = lambda x, s=s: x[s]  # noqa: E731
        alone, m = single(jax.tree_util.tree_map(pick, states),
                          jax.tree_util.tree_map(pick, batches))
        assert _close(alone.params, jax.tree_util.tree_map(pick, new.params))
        assert float(m["loss"]) == pytest.approx(float(metrics["loss"][s]), rel=1e-5)


def _run(config, steps):
    opt = make_optimizer(config)
    update = jax.jit(make_update(q_apply, opt, config))
    state = init_train_state(_params(jax.random.key(0)), opt)
    history = [state]
    for k in range(steps):
        state, _ = update(state, _batch(jax.random.key(k + 1)))
        history.append(state)
    return history


def test_hard_target_update_every_period():
    h = _run(DDQNConfig(target_update="hard", target_period=3), 4)
    assert _close(h[1].target_params, h[0].params) and _close(h[2].target_params, h[0].params)
    assert not _close(h[2].params, h[0].params)
    assert _close(h[3].target_params, h[3].params)  # copied after the 3rd update
    assert _close(h[4].target_params, h[3].params)  # and held until the 6th


def test_soft_and_soft_plus_hard_target_updates():
    tau = 0.25
    h = _run(DDQNConfig(target_update="soft", tau=tau, target_period=2), 2)
    mix = lambda p, t: tau * p + (1 - tau) * t  # noqa: E731
    want1 = jax.tree_util.tree_map(mix, h[1].params, h[0].params)
    assert _close(h[1].target_params, want1)
    want2 = jax.tree_util.tree_map(mix, h[2].params, want1)
    assert _close(h[2].target_params, want2)  # plain soft: no copy at the period
    assert not _close(h[2].target_params, h[2].params)
    h = _run(DDQNConfig(target_update="soft+hard", tau=tau, target_period=2), 2)
    assert _close(h[1].target_params, jax.tree_util.tree_map(mix, h[1].params, h[0].params))
    assert _close(h[2].target_params, h[2].params)  # the released code's hard copy


def test_grad_clipping_option_builds_and_runs():
    config = DDQNConfig(max_grad_norm=1e-3)
    opt = make_optimizer(config)
    state = init_train_state(_params(jax.random.key(0)), opt)
    plain = optax.adam(1e-3)
    assert jax.tree_util.tree_structure(state.opt_state) != jax.tree_util.tree_structure(
        plain.init(state.params))
    new, metrics = jax.jit(make_update(q_apply, opt, config))(state, _batch(jax.random.key(1)))
    assert float(metrics["grad_norm"]) > 1e-3  # reported before clipping
    assert not _close(new.params, state.params)


def test_seed_axis_map_equals_vmap_and_auto_rule():
    from qrl.train.seed_axis import over_seeds, resolve_seed_axis

    update, _, states, batches = _seeded(3)
    by_vmap, m_vmap = jax.jit(over_seeds(update, "vmap"))(states, batches)
    for mode in ("map", "unroll"):
        other, m_other = jax.jit(over_seeds(update, mode))(states, batches)
        assert _close(by_vmap.params, other.params)
        np.testing.assert_allclose(m_vmap["loss"], m_other["loss"], rtol=1e-5)
        assert not np.allclose(other.params["w"][0], other.params["w"][1])  # seeds differ
    assert resolve_seed_axis("auto", "D15Q", backend="cpu") == "map"
    assert resolve_seed_axis("auto", "C15D", backend="cpu") == "map"
    assert resolve_seed_axis("auto", "D5Q", qubits=14, backend="cpu") == "map"
    assert resolve_seed_axis("auto", "D10Q", backend="cpu") == "vmap"
    assert resolve_seed_axis("auto", "C10Q", backend="cpu") == "unroll"
    assert resolve_seed_axis("auto", "classical", backend="cpu") == "unroll"
    assert resolve_seed_axis("auto", "classical-small", backend="cpu") == "vmap"
    assert resolve_seed_axis("auto", "D15Q", backend="gpu") == "vmap"
    assert resolve_seed_axis("vmap", "D15Q", backend="cpu") == "vmap"
    with pytest.raises(ValueError, match="seed axis"):
        resolve_seed_axis("pmap", "D5Q")

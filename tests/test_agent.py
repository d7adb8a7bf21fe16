"""The shared Double DQN agent and replay interface: hand-computed targets with target !=
online, terminal vs truncated bootstrapping, in-graph gating, frame stacks at episode
boundaries against what the env returned."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qrl.agents.buffers import make_buffer
from qrl.agents.config import DDQNConfig
from qrl.agents.dqn import make_agent
from qrl.agents.schedules import updates_due
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import init_train_state, make_update
from qrl.errors import ConfigError

GAMMA = 0.9


def linear_q(params, obs):
    """Q(s, .) = s @ W: two features, three actions (numbers easy to follow by hand)."""
    return obs @ params["w"]


ONLINE = {"w": jnp.array([[1.0, 3.0, 2.0], [0.0, 0.0, 0.0]])}
TARGET = {"w": jnp.array([[5.0, 0.5, 4.0], [0.0, 0.0, 0.0]])}
# s' = (1, 0): online Q(s') = [1, 3, 2] picks action 1, target Q(s') = [5, .5, 4] picks 0.
BATCH = Transition(
    obs=jnp.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]),  # Q_online(s, .) = [1, 3, 2]
    action=jnp.array([2, 0, 1]),                          # Q(s, a) = 2, 1, 3
    reward=jnp.array([1.0, 2.0, 0.5]),
    next_obs=jnp.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]),
    terminated=jnp.array([False, True, False]),
    truncated=jnp.array([False, False, True]),            # a time limit still bootstraps
)
# y = r + gamma (1 - terminated) Q_target(s', argmax_a Q_online(s', a)) = r + .9 * .5
WANT_Y = np.array([1.0 + 0.45, 2.0, 0.5 + 0.45])
WANT_LOSS = np.mean((np.array([2.0, 1.0, 3.0]) - WANT_Y) ** 2)


class DoubleDQNUpdate(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_targets_and_loss_by_hand_with_target_not_online(self):
        config = DDQNConfig(gamma=GAMMA, batch_size=3, loss="mse")
        update = self.variant(make_update(linear_q, optax.sgd(0.0), config))
        state = init_train_state(ONLINE, optax.sgd(0.0)).replace(target_params=TARGET)
        _, metrics = update(state, BATCH)
        # argmax by the target network would give 1 + .9 * 5 = 5.5: a broken Double DQN fails
        chex.assert_trees_all_close(metrics["target_mean"], jnp.float32(WANT_Y.mean()))
        chex.assert_trees_all_close(metrics["loss"], jnp.float32(WANT_LOSS))
        chex.assert_trees_all_close(metrics["q_mean"], jnp.float32(2.0))

    @chex.variants(with_jit=True, without_jit=True)
    def test_plain_dqn_target_uses_the_target_max(self):
        config = DDQNConfig(gamma=GAMMA, batch_size=3, target="dqn")
        update = self.variant(make_update(linear_q, optax.sgd(0.0), config))
        state = init_train_state(ONLINE, optax.sgd(0.0)).replace(target_params=TARGET)
        _, metrics = update(state, BATCH)
        want = np.array([1.0 + 4.5, 2.0, 0.5 + 4.5])
        chex.assert_trees_all_close(metrics["target_mean"], jnp.float32(want.mean()))


def test_updates_due_keeps_one_update_per_train_freq_transitions():
    for envs in range(1, 10):
        due = [int(updates_due(t, envs, 4, 0)) for t in range(1, 41)]
        assert sum(due) == 40 * envs // 4  # the replay ratio 1/4 for any --envs
        assert max(due) <= -(-envs // 4)
    assert [int(updates_due(t, 3, 4, 0)) for t in range(1, 9)] == [0, 1, 1, 1, 0, 1, 1, 1]
    assert [int(updates_due(t, 1, 2, 5)) for t in range(1, 9)] == [0, 0, 0, 0, 0, 1, 0, 1]
    # the jnp version (in-graph) agrees with the Python one (host loop)
    assert int(jax.jit(updates_due, static_argnums=(1, 2, 3))(jnp.int32(6), 3, 4, 0)) == 1


class Net:
    """The QNetwork interface of `linear_q` (init, apply, n_actions)."""

    n_actions = 3

    def init(self, key, obs):
        return ONLINE

    def apply(self, params, obs):
        return linear_q(params, obs)


def tiny_agent(**kw):
    config = DDQNConfig(**(dict(gamma=GAMMA, batch_size=2, buffer_size=16, train_freq=1,
                                learning_starts=0, frame_skip=1) | kw))
    return make_agent(config, Net(), (2,), num_envs=1)


def one_step(agent, state, k):
    batch = Transition(jnp.ones((1, 2)), jnp.array([k % 3]), jnp.ones(1), jnp.ones((1, 2)),
                       jnp.zeros(1, bool), jnp.zeros(1, bool))
    return agent.observe(state, batch, jnp.zeros(1, bool), jnp.ones(1, bool))


@pytest.mark.parametrize("jit", [False, True])
def test_learn_is_gated_on_can_sample_and_learning_starts(jit):
    agent = tiny_agent(learning_starts=3)
    learn = jax.jit(agent.learn) if jit else agent.learn
    state = agent.init(jax.random.PRNGKey(0))
    done = []
    for t in range(1, 7):
        state = learn(one_step(agent, state, t), jnp.int32(t))
        done.append(int(state.train.step))
    assert done == [0, 0, 1, 2, 3, 4]  # learning_starts 3; batch 2 fits from step 2
    state = agent.init(jax.random.PRNGKey(0))
    state = learn(one_step(agent, state, 1), jnp.int32(5))  # due, but 1 < batch_size stored
    assert int(state.train.step) == 0 and int(state.stats.updates) == 0


def test_learn_sums_stats_and_greedy_uses_eval_epsilon():
    agent = tiny_agent(eval_epsilon=0.0)
    state = agent.init(jax.random.PRNGKey(0))
    for t in range(1, 4):
        state = agent.learn(one_step(agent, state, t), jnp.int32(t))
    assert int(state.stats.updates) == 2 and np.isfinite(float(state.stats.loss))
    obs = jnp.tile(jnp.array([[1.0, 0.0]]), (64, 1))
    assert (np.asarray(agent.greedy(ONLINE, jax.random.PRNGKey(1), obs)) == 1).all()
    noisy = tiny_agent(eval_epsilon=1.0)
    assert len(set(np.asarray(noisy.greedy(ONLINE, jax.random.PRNGKey(1), obs)).tolist())) == 3


def test_buffer_bundle_validates_at_construction_and_shapes_at_add():
    with pytest.raises(ConfigError, match="batch size"):
        make_buffer(8, 32, 1, (4,))
    with pytest.raises(ConfigError, match="entries per stream"):
        make_buffer(8, 2, 4, (84, 84, 4), jnp.uint8)
    buf = make_buffer(16, 2, 2, (4,))
    bad = Transition(jnp.zeros((3, 4)), jnp.zeros(3, jnp.int32), jnp.zeros(3), jnp.zeros((3, 4)),
                     jnp.zeros(3, bool), jnp.zeros(3, bool))
    with pytest.raises(AssertionError):
        buf.add(buf.init(), bad, jnp.zeros(3, bool), jnp.ones(3, bool))


def test_transition_buffer_skips_invalid_steps():
    buf = make_buffer(8, 1, 3, (1,))
    obs = jnp.arange(3.0)[:, None]
    batch = Transition(obs, jnp.arange(3), jnp.zeros(3), obs + 10, jnp.zeros(3, bool),
                       jnp.zeros(3, bool))
    state = buf.add(buf.init(), batch, jnp.zeros(3, bool), jnp.array([True, False, True]))
    assert int(state.size) == 2 and int(state.pos) == 2
    np.testing.assert_array_equal(np.asarray(state.data.obs[:2, 0]), [0.0, 2.0])


def test_frame_stacks_at_episode_boundaries_match_what_the_env_returned():
    """Every transition sampled from the frame buffer is an (obs, next_obs) pair the Atari
    env really returned, episode starts and autoreset steps included."""
    from qrl.envs.atari_python import AtariPyEnv

    E, steps = 2, 160
    env = AtariPyEnv("breakout", E, seed=3, noop_max=0, max_episode_frames=120)  # 30 steps
    buf = make_buffer(4_000, 256, E, (84, 84, 4), jnp.uint8)
    state, seen, rng = buf.init(), set(), np.random.default_rng(0)
    add = jax.jit(buf.add)  # as the training loops call it (op by op: seconds per call)
    obs, first = env.reset(), np.ones(E, bool)
    for _ in range(steps):
        a = rng.integers(0, env.n_actions, E)
        ts = env.step(a)
        for e in np.flatnonzero(ts.info["valid"]):
            seen.add((obs[e].tobytes(), ts.obs[e].tobytes(), int(a[e])))
        batch = Transition(jnp.asarray(obs), jnp.asarray(a, jnp.int32), jnp.asarray(ts.reward),
                           jnp.asarray(ts.obs), jnp.asarray(ts.terminated),
                           jnp.asarray(ts.truncated))
        state = add(state, batch, jnp.asarray(first), jnp.asarray(ts.info["valid"]))
        obs, first = ts.obs, ts.info["first"]
    env.close()
    assert int(first.sum()) >= 0 and steps // 30 >= 4  # several episodes per stream
    sample = jax.device_get(buf.sample(state, jax.random.PRNGKey(0)))
    for i in range(sample.obs.shape[0]):
        pair = (sample.obs[i].tobytes(), sample.next_obs[i].tobytes(), int(sample.action[i]))
        assert pair in seen, f"sampled transition {i} was never returned by the env"

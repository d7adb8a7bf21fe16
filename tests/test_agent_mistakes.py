"""Hand-computed numbers that catch a broken agent: each realistic one-line mistake below
was planted (one at a time, never committed) and fails at least the test named after it.
Mistakes the older fast tests already caught are listed with theirs.

TD targets and losses (qrl/agents/targets.py)
- double-DQN argmax taken from the target net: test_double_target_by_hand
  (and test_targets_update::test_double_vs_plain_target_hand_numbers)
- double-DQN value read from the online net: test_double_target_by_hand
- terminal mask inverted (bootstrap only at terminals): test_double_target_by_hand
- gamma hard-coded to 0.99 (the config's ignored): test_double_target_by_hand
- plain DQN's max replaced by min: test_plain_target_by_hand
- huber threshold 2 instead of 1: test_losses_by_hand
- huber linear part `|e| - 1`: test_losses_by_hand
- mse halved: test_losses_by_hand
- no stop_gradient on the target: test_losses_by_hand
Exploration (qrl/agents/schedules.py)
- linear epsilon not clipped after its duration: test_linear_epsilon_endpoints
- linear epsilon start and end swapped: test_linear_epsilon_endpoints
- multiplicative epsilon floored with min instead of max: test_multiplicative_epsilon_by_hand
- multiplicative epsilon one episode ahead: test_multiplicative_epsilon_by_hand
- explore when u > epsilon: test_epsilon_greedy_extremes
- random actions over all actions, not the first n_valid: test_epsilon_greedy_extremes
Update schedule (schedules.updates_due, update.py)
- learning starts at > instead of >= transitions: test_updates_due_by_hand
- learning_starts compared with vector steps, not transitions: test_updates_due_by_hand
- a fixed E // train_freq updates per step: test_updates_due_by_hand
- hard copy at step % period == 1: test_target_updates_by_hand
- soft update with params and target swapped: test_target_updates_by_hand
- target updated from the pre-update parameters: test_target_updates_by_hand
- target network initialised to zeros: test_target_updates_by_hand
- lr schedule from lr_end to learning_rate: test_targets_update::test_lr_schedule_endpoints
- loss summed over the batch, not averaged: test_update_loss_by_hand
- TD target bootstrapped from the online net: test_update_loss_by_hand
Replay (transition_buffer.py, frame_buffer.py)
- sampling over the whole capacity before it is full: test_transition_ring_by_hand
- sampling misses the newest slot (size - 1): test_transition_ring_by_hand
- ring position modulo capacity - 1: test_transition_ring_by_hand
- size not capped at capacity: test_transition_ring_by_hand
- frame stacks after a wrap allowed to reach one frame past the oldest:
  test_frame_buffer::test_wrap_around_never_reads_overwritten_frames
- the newest entry (no next frame yet) sampled: test_frame_ring_valid_entries_by_hand
- next_obs masked with obs's episode starts: test_frame_stack_across_episodes_by_hand
- episode starts ignored in stacks: test_frame_stack_across_episodes_by_hand
- terminated read from truncated: test_frame_stack_across_episodes_by_hand
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from qrl.agents import DDQNConfig, Transition, init_train_state, make_optimizer, make_update
from qrl.agents import frame_buffer as fb
from qrl.agents import transition_buffer as tb
from qrl.agents.schedules import (
    epsilon_greedy,
    linear_epsilon,
    multiplicative_epsilon,
    updates_due,
)
from qrl.agents.targets import double_q_target, dqn_target, td_loss


def test_double_target_by_hand():
    online = jnp.array([1.0, 3.0, 2.0])   # online argmax: action 1
    target = jnp.array([10.0, 5.0, 7.0])  # target's value of action 1: 5
    assert float(double_q_target(online, target, 1.0, False, 0.5)) == pytest.approx(3.5)
    assert float(double_q_target(online, target, 1.0, True, 0.5)) == pytest.approx(1.0)
    assert float(double_q_target(online, target, -2.0, False, 0.9)) == pytest.approx(2.5)


def test_plain_target_by_hand():
    target = jnp.array([10.0, 5.0, 7.0])
    assert float(dqn_target(target, 1.0, False, 0.5)) == pytest.approx(6.0)
    assert float(dqn_target(target, 1.0, True, 0.5)) == pytest.approx(1.0)


@pytest.mark.parametrize("error, mse, huber", [
    (0.5, 0.25, 0.125), (1.0, 1.0, 0.5), (1.5, 2.25, 1.0), (-3.0, 9.0, 2.5), (4.0, 16.0, 3.5)])
def test_losses_by_hand(error, mse, huber):
    q = jnp.array([0.0, error])
    assert float(td_loss(q, 1, 0.0, "mse")) == pytest.approx(mse)
    assert float(td_loss(q, 1, 0.0, "huber")) == pytest.approx(huber)
    for kind in ("mse", "huber"):
        assert float(jax.grad(lambda y, k=kind: td_loss(q, 1, y, k))(0.0)) == 0.0
    slope = float(jax.grad(lambda x: td_loss(x, 1, 0.0, "huber"))(q)[1])
    assert slope == pytest.approx(float(np.clip(error, -1, 1)))


def test_linear_epsilon_endpoints():
    eps = [float(linear_epsilon(t, 1.0, 0.1, 100)) for t in (0, 50, 100, 250)]
    assert eps == pytest.approx([1.0, 0.55, 0.1, 0.1])


def test_multiplicative_epsilon_by_hand():
    eps = [float(multiplicative_epsilon(e, 1.0, 0.5, 0.1)) for e in (0, 1, 2, 3, 4, 50)]
    assert eps == pytest.approx([1.0, 0.5, 0.25, 0.125, 0.1, 0.1])


def test_epsilon_greedy_extremes():
    q = jnp.array([0.0, 0.0, 5.0, 1.0])
    keys = jax.random.split(jax.random.key(0), 400)
    greedy = jax.vmap(lambda k: epsilon_greedy(k, q, 0.0))(keys)
    assert set(np.asarray(greedy).tolist()) == {2}
    q2 = jnp.array([0.0, 5.0, 9.0, 9.0])  # actions 2, 3 are not valid here
    explore = np.asarray(jax.vmap(lambda k: epsilon_greedy(k, q2, 1.0, 2))(keys))
    assert set(explore.tolist()) == {0, 1}
    assert 0.4 < explore.mean() < 0.6  # uniform over the two
    assert set(np.asarray(jax.vmap(lambda k: epsilon_greedy(k, q2, 0.0, 2))(keys))
               .tolist()) == {1}


def test_updates_due_by_hand():
    # 3 envs, one update per 4 transitions, learning from 6 transitions on:
    # step t stores 3t transitions; owed = 3t // 4 - 3(t-1) // 4
    got = [updates_due(t, 3, 4, 6) for t in range(1, 9)]
    assert got == [0, 1, 1, 1, 0, 1, 1, 1]
    assert [updates_due(t, 3, 4, 7) for t in range(1, 4)] == [0, 0, 1]
    assert [updates_due(t, 8, 2, 0) for t in (1, 2)] == [4, 4]


def _linear_q(params, obs):
    return obs @ params["w"]


def _one_hot_batch():
    obs = jnp.array([[1.0, 0.0], [0.0, 1.0]])
    return Transition(obs=obs, action=jnp.array([0, 1]), reward=jnp.array([1.0, 0.0]),
                      next_obs=jnp.array([[0.0, 1.0], [1.0, 0.0]]),
                      terminated=jnp.array([False, True]), truncated=jnp.array([False, False]))


def test_update_loss_by_hand():
    """Q(s) = s @ W with one-hot states; W = [[1, 2], [3, 4]], target W' = [[0, 5], [6, 0]],
    gamma 0.5, mse. Sample 0: Q(s0, 0) = 1; s1's online argmax is 1 (Q 3, 4), target value
    W'[1, 1] = 0: y = 1 + 0.5 * 0 = 1, error 0. Sample 1: Q(s1, 1) = 4, terminal: y = 0,
    error 4. Mean loss (0 + 16) / 2 = 8."""
    cfg = DDQNConfig(gamma=0.5, loss="mse", lr_schedule="constant", learning_rate=1e-9,
                     target_update="hard", target_period=1000)
    opt = make_optimizer(cfg, 1)
    update = make_update(_linear_q, opt, cfg)
    state = init_train_state({"w": jnp.array([[1.0, 2.0], [3.0, 4.0]])}, opt)
    state = state.replace(target_params={"w": jnp.array([[0.0, 5.0], [6.0, 0.0]])})
    _, metrics = update(state, _one_hot_batch())
    assert float(metrics["loss"]) == pytest.approx(8.0)
    assert float(metrics["target_mean"]) == pytest.approx(0.5)


def test_target_updates_by_hand():
    """SGD (lr 0.5) on one scalar weight q = w, target 0 (terminal, reward 0), mse:
    grad 2w, so w: 4 -> 0 after one update (w - 0.5 * 2w). The target after update n:
    hard period 2: 4, 0 (copied at n = 2); soft tau 0.25 from the post-update w:
    0.25 * w_new + 0.75 * t."""
    batch = Transition(obs=jnp.ones((1, 1)), action=jnp.zeros(1, jnp.int32),
                       reward=jnp.zeros(1), next_obs=jnp.ones((1, 1)),
                       terminated=jnp.ones(1, bool), truncated=jnp.zeros(1, bool))

    def targets(cfg, n):
        opt = optax.sgd(0.25)
        update = make_update(_linear_q, opt, cfg)
        state = init_train_state({"w": jnp.array([[4.0]])}, opt)
        out = []
        for _ in range(n):
            state, _ = update(state, batch)
            out += [float(state.params["w"][0, 0]), float(state.target_params["w"][0, 0])]
        return out

    hard = targets(DDQNConfig(loss="mse", target_update="hard", target_period=2), 3)
    # sgd(0.25) on (w - 0)^2: w <- w - 0.25 * 2w = w / 2
    assert hard == pytest.approx([2.0, 4.0, 1.0, 1.0, 0.5, 1.0])  # (w, target) per update
    soft = targets(DDQNConfig(loss="mse", target_update="soft", tau=0.25), 2)
    assert soft == pytest.approx([2.0, 3.5, 1.0, 2.875])


def test_transition_ring_by_hand():
    example = Transition(jnp.zeros(1), jnp.zeros((), jnp.int32), jnp.zeros(()),
                         jnp.zeros(1), jnp.zeros((), bool), jnp.zeros((), bool))
    state = tb.init(3, example)

    def put(state, rewards):
        n = len(rewards)
        batch = Transition(jnp.zeros((n, 1)), jnp.zeros(n, jnp.int32), jnp.array(rewards),
                           jnp.zeros((n, 1)), jnp.zeros(n, bool), jnp.zeros(n, bool))
        return tb.add(state, batch)

    state = put(state, [1.0, 2.0])
    keys = jax.random.split(jax.random.key(1), 200)
    drawn = {float(r) for k in keys for r in tb.sample(state, k, 4).reward}
    assert drawn == {1.0, 2.0}  # only filled slots, the newest included
    state = put(state, [3.0, 4.0])
    state = put(state, [5.0])
    assert np.asarray(state.data.reward).tolist() == [4.0, 5.0, 3.0]
    assert (int(state.pos), int(state.size)) == (2, 3)
    drawn = {float(r) for k in keys for r in tb.sample(state, k, 4).reward}
    assert drawn == {3.0, 4.0, 5.0}


def _frames(state, frames, firsts, terms=None):
    for i, (f, first) in enumerate(zip(frames, firsts, strict=True)):
        term = False if terms is None else terms[i]
        state = fb.add(state, jnp.full((1, 2, 2), f, jnp.uint8), jnp.array([i % 3]),
                       jnp.array([float(f)]), jnp.array([term]), jnp.array([False]),
                       jnp.array([first]), jnp.array([True]))
    return state


def test_frame_ring_valid_entries_by_hand():
    state = fb.init(6, 1, (2, 2), stack_size=2)
    state = _frames(state, [1, 2, 3], [True, False, False])
    # entries 0, 1 have their next frame; entry 2 (the newest) does not
    assert np.asarray(fb.valid_mask(state))[0].tolist() == [True, True, False, False, False,
                                                            False]


def test_frame_stack_across_episodes_by_hand():
    """Stack 2; frames 1 2 | 3 4 (an episode starts at frame 3, ended terminal at frame 2's
    step). Entry 1 (frame 2): obs [1, 2], next [0, 3] (frame 2 is not in frame 3's episode),
    terminated; entry 2 (frame 3): obs [0, 3], next [3, 4]."""
    state = fb.init(8, 1, (2, 2), stack_size=2)
    state = _frames(state, [1, 2, 3, 4], [True, False, True, False],
                    terms=[False, True, False, False])
    mask = np.asarray(fb.valid_mask(state))[0]
    assert mask.tolist()[:4] == [True, True, True, False]
    seen = {}
    for k in jax.random.split(jax.random.key(2), 60):
        b = fb.sample(state, k, 8)
        for j in range(8):
            seen[float(b.reward[j])] = (np.asarray(b.obs[j, 0, 0]).tolist(),
                                        np.asarray(b.next_obs[j, 0, 0]).tolist(),
                                        bool(b.terminated[j]))
    assert seen[2.0] == ([1, 2], [0, 3], True)
    assert seen[3.0] == ([0, 3], [3, 4], False)
    assert seen[1.0] == ([0, 1], [1, 2], False)


def test_config_choices_reach_the_update():
    """The loss kind reaches the update (mse 8 above; huber of errors 0 and 4: 3.5 / 2)."""
    cfg = DDQNConfig(gamma=0.5, loss="huber", lr_schedule="constant", learning_rate=1e-9)
    opt = make_optimizer(cfg, 1)
    update = make_update(_linear_q, opt, cfg)
    state = init_train_state({"w": jnp.array([[1.0, 2.0], [3.0, 4.0]])}, opt)
    state = state.replace(target_params={"w": jnp.array([[0.0, 5.0], [6.0, 0.0]])})
    _, metrics = update(state, _one_hot_batch())
    assert float(metrics["loss"]) == pytest.approx(1.75)
    assert dataclasses.replace(cfg, loss="mse").loss == "mse"

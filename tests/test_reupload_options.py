"""The re-uploading hybrid's options (docs/model.md §8): input scaling, near-identity init, the
encoder's last activation, reward scaling, the reduced Pong action set and the Pong
protocol; each against numbers written out by hand."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents.config import DDQNConfig
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import init_train_state, make_optimizer, make_update
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, make_q_network


def net_and_params(**kw):
    config = ModelConfig(variant=kw.pop("variant", "D3D"), arch="reupload",
                         layers=kw.pop("layers", 2), **kw)
    net = make_q_network(config, (4,), 2)
    return net, net.init(jax.random.PRNGKey(1), jnp.zeros((1, 4)))


def test_init_near_identity_is_the_default_and_uniform_an_option():
    _, params = net_and_params()
    w = np.asarray(params["params"]["circuit_weights"])
    assert w.shape == (3 * 3 * 3,)
    assert np.abs(w).max() < 0.2 and 0.01 < w.std() < 0.06  # N(0, (0.01 pi)^2): std 0.031
    _, params = net_and_params(init="uniform")
    w = np.asarray(params["params"]["circuit_weights"])
    assert w.min() >= 0 and w.max() < 2 * np.pi and w.std() > 1.0


def test_input_scaling_multiplies_each_encoding_angle():
    net, params = net_and_params(input_scaling=True)
    scale = params["params"]["input_scale"]
    assert scale.shape == (3 * 2,) and np.all(np.asarray(scale) == 1.0)
    assert net.param_counts(params)["circuit_params"] == 27 + 6
    obs = jnp.asarray([[0.3, -1.0, 0.5, 2.0]])
    plain, plain_params = net_and_params()
    # scale 1: the same Q-values as the network without scaling (same encoder, weights, head)
    shared = {"params": {**plain_params["params"], "input_scale": scale}}
    np.testing.assert_allclose(net.apply(shared, obs), plain.apply(plain_params, obs),
                               atol=1e-6)
    # scale 0: the encoder is cut off; every angle 0, so the Q-values ignore the observation
    zero = {"params": {**shared["params"], "input_scale": jnp.zeros(6)}}
    np.testing.assert_allclose(net.apply(zero, obs), net.apply(zero, obs * 0 + 7.0),
                               atol=1e-6)
    assert not np.allclose(net.apply(shared, obs), net.apply(shared, obs * 0 + 7.0))


@pytest.mark.parametrize("activation,fn", [("tanh", np.tanh), ("relu",
                                                               lambda y: np.maximum(y, 0))])
def test_encoder_last_activation(activation, fn):
    linear, params = net_and_params()
    act, _ = net_and_params(encoder_activation=activation)
    obs = jnp.asarray([[0.3, -1.0, 0.5, 2.0], [1.0, 0.2, -0.4, -3.0]]) * 5
    enc = params["params"]["encoder"]
    y = linear.module.encoder.apply({"params": enc}, obs)
    got = act.module.encoder.apply({"params": enc}, obs)
    assert np.asarray(y).min() < 0 < np.asarray(y).max()  # both signs: relu could be wrong
    np.testing.assert_allclose(got, fn(np.asarray(y)), atol=1e-6)


def test_reupload_options_give_one_line_errors():
    with pytest.raises(ConfigError, match="encoder-activation"):
        net_and_params(encoder_activation="sigmoid")
    with pytest.raises(ConfigError, match="at least 6 qubits"):
        make_q_network(ModelConfig(variant="C4Q", arch="reupload"), (84, 84, 4), 6)
    with pytest.raises(ConfigError, match="--layers"):
        make_q_network(ModelConfig(variant="D5D", layers=3), (4,), 2)


def test_reward_scale_multiplies_rewards_before_the_td_target():
    """Q(s, a) = w[a] . obs by hand: target = c r + gamma max_a' Q_target(s', a')."""
    batch = Transition(jnp.asarray([[1.0, 0.0]]), jnp.asarray([0]), jnp.asarray([2.0]),
                       jnp.asarray([[0.0, 1.0]]), jnp.asarray([False]), jnp.asarray([False]))
    w = jnp.asarray([[0.5, 0.1], [0.2, 0.3]])  # w[action] . obs
    q = lambda p, o: o @ p["w"].T  # noqa: E731
    for scale in (1.0, 10.0):
        cfg = DDQNConfig(target="dqn", loss="mse", gamma=0.9, lr_schedule="constant",
                         reward_scale=scale)
        opt = make_optimizer(cfg)
        _, m = make_update(q, opt, cfg)(init_train_state({"w": w}, opt), batch)
        target = scale * 2.0 + 0.9 * max(0.1, 0.3)
        assert np.isclose(float(m["target_mean"]), target)
        assert np.isclose(float(m["loss"]), (0.5 - target) ** 2)
    with pytest.raises(ConfigError, match="reward_scale"):
        DDQNConfig(reward_scale=0.0)


def test_reduced_pong_actions_are_noop_right_left():
    from ale_py import Action, ALEInterface

    from qrl.envs.action_subset import ACTION_SETS, action_indices
    from qrl.envs.atari import _rom_path, check_game

    idx = action_indices("pong", ACTION_SETS["reduced"])
    ale = ALEInterface()
    ale.loadROM(str(_rom_path(check_game("pong"))))
    minimal = list(ale.getMinimalActionSet())
    assert [minimal[i] for i in idx] == [Action.NOOP, Action.RIGHT, Action.LEFT]
    assert idx == (0, 2, 3)  # ['NOOP', 'FIRE', 'RIGHT', 'LEFT', 'RIGHTFIRE', 'LEFTFIRE']


def test_action_subset_executes_the_chosen_actions():
    from qrl.envs.action_subset import ActionSubset
    from qrl.envs.common import HostStep

    class Recorder:
        num_envs, n_actions, observation_shape = 2, 6, (1,)

        def step(self, actions):
            self.last = np.asarray(actions)
            return HostStep(np.zeros((2, 1)), np.zeros(2), np.zeros(2, bool),
                            np.zeros(2, bool), {"action": np.asarray(actions)})

    env = ActionSubset(Recorder(), (0, 2, 3))
    assert env.n_actions == 3
    ts = env.step([2, 1])
    assert env.env.last.tolist() == [3, 2] and ts.info["action"].tolist() == [2, 1]
    with pytest.raises(ValueError):
        env.step([3, 0])


def test_freinberger_protocol_for_pong():
    from experiments.atari import config_from_args, parser

    args = parser().parse_args(["--arch", "reupload", "--variant", "C5D", "--game", "pong",
                                "--protocol", "freinberger", "--actions", "reduced",
                                "--reward-scale", "10", "--frames", "40000000",
                                "--seeds", "1", "--buffer", "100000"])
    c = config_from_args(args)
    a = c.agent
    assert (a.loss, a.gamma, a.optimizer, a.batch_size, a.train_freq) == (
        "mse", 0.99, "adam", 64, 4)
    assert (a.buffer_size, a.learning_starts, a.target_period) == (100_000, 20_000, 2_000)
    assert (a.epsilon_schedule, a.epsilon_start, a.epsilon_end, a.epsilon_duration) == (
        "linear", 1.0, 0.01, 250_000)
    assert a.lr_schedule == "constant" and a.reward_scale == 10.0 and a.frame_skip == 4
    assert c.env.sticky == 0.0 and c.env.noop_max == 0 and c.env.actions == (0, 2, 3)
    assert c.total_frames // a.frame_skip == 10_000_000
    assert c.model.arch == "reupload" and c.model.circuit_init() == "near-identity"
    with pytest.raises(ConfigError, match="constant"):
        config_from_args(parser().parse_args(["--lr", "1e-3", "1e-4", "--frames", "1000"]))
    assert dataclasses.replace(a).reward_scale == 10.0


@pytest.mark.slow  # a Nature-trunk training on the CPU: ~80 s on the 2-core machine
def test_pong_command_starts_and_checkpoints_at_smoke_scale(tmp_path):
    from experiments.atari import config_from_args, parser
    from qrl.train.checkpoint import Checkpoints
    from qrl.train.runner import run

    args = parser().parse_args(["--arch", "reupload", "--variant", "C5D", "--game", "pong",
                                "--protocol", "freinberger", "--actions", "reduced",
                                "--reward-scale", "10", "--frames", "2000", "--seeds", "1",
                                "--eval-episodes", "1", "--eval-max-steps", "50",
                                "--checkpoint-every", "250", "--no-tensorboard"])
    results = run(config_from_args(args), tmp_path / "pong")
    assert results["finished"] and results["frames"] == 2000
    assert results["hardware_bill"]["updates_per_seed"] > 0
    assert Checkpoints(tmp_path / "pong" / "checkpoints").latest() == 500

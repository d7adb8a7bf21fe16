"""The serve probe (`qrl.analysis.atari_probe`, `experiments.atari_probe`): counts of lost
lives and of steps waiting to serve, against the env's own life counter and known policies."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import atari_probe
from qrl.agents.config import DDQNConfig
from qrl.analysis.atari_probe import load_q_function, probe
from qrl.envs.atari import make_atari
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, make_q_network
from qrl.train.checkpoint import Checkpoints
from qrl.train.config import EnvConfig, RunConfig

from conftest import main_exit


def always(action):
    return lambda obs: np.eye(4)[np.full(len(obs), action)]


def test_a_policy_that_always_fires_never_waits():
    p = probe(always(1), "breakout", games=3, envs=2, epsilon=0.0)
    assert (p.serves == 4).all()                      # Breakout: 5 lives, 4 serves a game
    assert (p.waits == 0).all() and p.wait_fraction == 0.0
    assert p.actions[1] == p.actions.sum()
    assert p.q_std == 0.0                             # the same Q for every state


def test_q_std_is_the_spread_of_the_q_values_over_states():
    rng = np.random.default_rng(0)
    p = probe(lambda obs: rng.normal(0.0, 2.0, (len(obs), 4)), "breakout", games=2, envs=2,
              epsilon=0.0)
    assert 1.8 < p.q_std < 2.2                        # N(0, 2) per action
    assert np.isnan(probe(None, "breakout", games=1, envs=1, epsilon=1.0).q_std)


def test_a_policy_that_never_fires_waits_from_its_first_lost_life():
    frames = 1600
    p = probe(always(0), "breakout", games=1, envs=1, seed=5, epsilon=0.0,
              max_episode_frames=frames)
    env = make_atari("breakout", 1, seed=5, max_episode_frames=frames)  # the same game
    env.reset()
    lives, t = 5, 0
    while lives == 5:
        lives, t = int(env.step(np.zeros(1, np.int64)).info["lives"][0]), t + 1
    env.close()
    assert p.serves[0] == 1
    assert p.waits[0] == p.lengths[0] - t             # every step after the loss waited
    assert p.lengths[0] == frames // 4                # cut by the time limit


@pytest.mark.slow  # ~40 s; the always-FIRE test already catches a FIRE counted as a wait
def test_random_play_waits_three_steps_per_serve():
    p = probe(None, "breakout", games=100, envs=8, seed=1, epsilon=1.0)
    assert p.serves.sum() == 400                      # 4 a game
    assert 2.4 < p.wait_per_serve < 3.6               # geometric(1/4): mean 3 (s.e. ~0.17)


def test_bad_epsilon_is_a_config_error():
    with pytest.raises(ConfigError, match="epsilon"):
        probe(None, "breakout", games=1, epsilon=1.5)


def fabricated_run(tmp_path, frames=12_345, sticky=0.0):
    """A run folder whose one checkpoint holds a `nature` network (and a stand-in buffer)."""
    cfg = RunConfig(env=EnvConfig("breakout", "atari", sticky=sticky),
                    model=ModelConfig(variant="nature"), agent=DDQNConfig(), seeds=2,
                    total_frames=10**6)
    run = tmp_path / "run"
    cfg.save(run)
    net = make_q_network(cfg.model, (84, 84, 4), 4)
    params = jax.vmap(lambda k: net.init(k, jnp.zeros((1, 84, 84, 4), jnp.uint8)))(
        jax.random.split(jax.random.PRNGKey(0), 2))
    state = {"train": {"params": params, "target_params": params},
             "buffer": {"frames": jnp.ones((2, 50, 84, 84), jnp.uint8)}}
    ckpt = Checkpoints(run / "checkpoints")
    ckpt.save(7, state, {"frames": frames})
    ckpt.close()
    return run, net, params


@pytest.mark.slow  # an Atari training run first; the probe CLI test stays fast
def test_load_q_function_reads_the_runs_network(tmp_path):
    run, net, params = fabricated_run(tmp_path)
    obs = np.random.default_rng(0).integers(0, 255, (3, 84, 84, 4), np.uint8)
    q, meta = load_q_function(run, seed=1)
    expected = net.apply(jax.tree.map(lambda a: a[1], params), jnp.asarray(obs))
    np.testing.assert_allclose(q(obs), np.asarray(expected), rtol=1e-5, atol=1e-6)
    assert meta["frames"] == 12_345 and meta["game"] == "breakout"
    with pytest.raises(ConfigError, match="seeds 0..1"):
        load_q_function(run, seed=2)


def test_a_run_without_checkpoints_is_a_config_error_and_stays_as_it_was(tmp_path):
    run = tmp_path / "fresh"
    RunConfig(env=EnvConfig("breakout", "atari"), model=ModelConfig(variant="nature"),
              agent=DDQNConfig(), seeds=1, total_frames=10**6).save(run)
    with pytest.raises(ConfigError, match="no checkpoint"):
        load_q_function(run)
    assert sorted(p.name for p in run.iterdir()) == ["config.json"]


# out of make test (CI time, ~40 s: one game with a nature network); the probe itself is
# tested in-process above and the CLI's bad input below
@pytest.mark.slow
def test_cli_probes_a_run_and_random_play(tmp_path):
    run, _, _ = fabricated_run(tmp_path, sticky=0.25)   # the run is probed with its own
    out = tmp_path / "probe.json"
    res = subprocess.run([sys.executable, "-m", "experiments.atari_probe", str(run), "--random",
                          "--games", "1", "--envs", "1", "--out", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "12,345" in res.stdout and "random" in res.stdout
    saved = json.loads(out.read_text())
    assert set(saved) == {str(run), "random"} and saved["random"]["games"] == 1
    assert saved[str(run)]["sticky"] == 0.25 and saved["random"]["sticky"] == 0.0


@pytest.mark.parametrize("args, message", [
    (["nosuch-run"], "no run folder at nosuch-run"),
    ([], "name at least one run folder"),
    (["--random", "--game", "breakout", "--epsilon", "2"], "epsilon"),
])
def test_cli_bad_input_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)  # nosuch-run is looked for (and must not be made) here
    code, _, err = main_exit(capsys, atari_probe, *args)
    assert code == 2, err
    assert len(err) == 1 and message in err[0], err
    assert list(tmp_path.iterdir()) == []

"""`serve=True`: right after a lost life the Atari env executes FIRE in place of the agent's
action (Breakout's serve), says so in info["action"], and the host loop stores that action.

The reference is the emulator's own life counter: with NOOPs only, a Breakout game without
the serve stops losing lives after the first (the ball is never served again), with it the
game loses all five lives quickly.
"""

import jax
import numpy as np
import pytest

from qrl.agents.config import DDQNConfig
from qrl.envs.atari import fire_action, make_atari
from qrl.envs.atari_python import AtariPyEnv
from qrl.models.qnetwork import ModelConfig
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.host_loop import HostStepper

STEPS = 400


def noop_rollout(env, steps=STEPS):
    """(lives, executed actions, episode_done) per step of `steps` NOOP steps of env 0."""
    lives, executed, done = [], [], []
    env.reset()
    for _ in range(steps):
        info = env.step(np.zeros(env.num_envs, np.int64)).info
        lives.append(int(info["lives"][0]))
        executed.append(int(info["action"][0]))
        done.append(bool(info["episode_done"][0]))
    env.close()
    return np.array(lives), np.array(executed), np.array(done)


def test_breakout_fire_is_action_1_and_pong_has_fire():
    assert fire_action("breakout") == 1  # NOOP, FIRE, RIGHT, LEFT (the minimal set)
    assert fire_action("pong") == 1


@pytest.mark.parametrize("build", [make_atari, AtariPyEnv], ids=["vector", "python"])
def test_without_serve_noops_stop_losing_lives(build):
    lives, executed, done = noop_rollout(build("breakout", 1, seed=3,
                                               max_episode_frames=4 * STEPS))
    assert not executed.any()                        # what the agent chose was done
    assert lives.min() == 4 and not done[:-1].any()  # one life lost, then no serve


@pytest.mark.parametrize("build", [make_atari, AtariPyEnv], ids=["vector", "python"])
def test_serve_fires_once_after_each_lost_life(build):
    lives, executed, done = noop_rollout(build("breakout", 1, seed=3, serve=True))
    end = int(np.flatnonzero(done)[0])               # the game ends: all lives lost
    assert end < 200
    lost = np.flatnonzero(np.diff(lives[:end]) < 0) + 1  # lives lost before the last
    assert len(lost) == 4                             # 5 -> 1 while the game went on
    fired = np.flatnonzero(executed[:end + 1] == 1)
    assert list(fired) == list(lost + 1)              # FIRE exactly on the step after each
    assert set(executed[:end + 1]) <= {0, 1}


@pytest.mark.slow
def test_host_loop_stores_the_executed_serve():
    cfg = RunConfig(env=EnvConfig("breakout", "atari", num_envs=2, serve=True),
                    model=ModelConfig(variant="classical-small"),
                    agent=DDQNConfig(buffer_size=4000, batch_size=8, learning_starts=10**9),
                    seeds=1, total_frames=STEPS * 8, chunk_steps=50, eval_every_frames=0,
                    tensorboard=False, checkpoint_minutes=0.0)
    stepper = HostStepper(cfg)
    chosen, executed, env_step = [], [], stepper.env.step

    def step(actions):
        ts = env_step(actions)
        chosen.append(np.asarray(actions).copy())
        executed.append(np.where(ts.info["valid"], ts.info["action"], -1))
        return ts

    stepper.env.step = step
    try:
        stepper.advance(0, STEPS)
        buf = jax.tree.map(lambda x: np.asarray(x[0]), stepper.state.buffer)
    finally:
        stepper.close()
    chosen, executed = np.array(chosen), np.array(executed)  # [T, E]
    served = (executed >= 0) & (executed != chosen)
    assert served.sum() >= 4                          # the serve replaced some actions
    stored = buf.action[:, :STEPS].T                  # [T, E]: slot t holds step t
    valid = (executed >= 0)[:-1]                      # the newest step is not stored yet
    np.testing.assert_array_equal(stored[:-1][valid], executed[:-1][valid])

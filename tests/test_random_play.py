"""Random-play baseline: counts, determinism, agreement with the env's own rewards, bad input."""

import numpy as np
import pytest

from experiments import random_play as random_play_cli
from qrl.analysis.random_play import random_play
from qrl.envs.atari import make_atari

from conftest import main_exit


def test_random_play_scores_are_the_env_rewards_summed_and_reproducible():
    a = random_play("breakout", games=3, envs=2, seed=5)
    b = random_play("breakout", games=3, envs=2, seed=5)
    assert a.returns.shape == (3,) and a.lengths.shape == (3,)
    np.testing.assert_array_equal(a.returns, b.returns)
    # independent bookkeeping: sum the env's per-step rewards of the same random actions
    env = make_atari("breakout", 2, seed=5, clip_reward=True)
    rng = np.random.default_rng(5)
    env.reset()
    running, lengths, done_returns, done_lengths = np.zeros(2), np.zeros(2, int), [], []
    while len(done_returns) < 3:
        st = env.step(rng.integers(env.n_actions, size=2))
        valid = st.info["valid"]
        running += np.where(valid, st.reward, 0.0)
        lengths += valid
        for e in np.flatnonzero(st.info["episode_done"]):
            done_returns.append(running[e])
            done_lengths.append(lengths[e])
            running[e], lengths[e] = 0.0, 0
    env.close()
    np.testing.assert_array_equal(a.returns, np.asarray(done_returns[:3]))
    np.testing.assert_array_equal(a.lengths, np.asarray(done_lengths[:3]))
    assert (a.lengths > 50).all()  # five lives of Breakout last more than 50 agent steps


def test_random_play_rejects_bad_counts():
    with pytest.raises(ValueError, match="games and envs"):
        random_play("breakout", games=0)


def test_random_play_cli_bad_game_is_one_line_and_exit_2(capsys):
    code, _, err = main_exit(capsys, random_play_cli, "--game", "nosuch", "--games", "1")
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: unknown Atari game 'nosuch'"), err


def test_random_play_cli_bad_sticky_is_one_line_and_exit_2(capsys):
    code, _, err = main_exit(capsys, random_play_cli, "--sticky", "1.5", "--games", "1")
    assert code == 2, err
    assert len(err) == 1 and "sticky" in err[0] and "[0, 1]" in err[0], err

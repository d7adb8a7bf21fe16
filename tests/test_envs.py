"""Tests for qrl.envs: Atari wrapper, pure-JAX gymnax wrapper, host CartPole."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.envs import atari, gymnasium_cartpole, jax_envs
from qrl.envs.atari import RomNotInstalledError, check_game, make_atari
from qrl.errors import ConfigError

# ----------------------------------------------------------------------------- Atari


@pytest.mark.parametrize("game,actions", [("pong", 6), ("breakout", 4)])
def test_atari_shapes_dtypes_and_frame_stack(game, actions):
    assert atari.n_actions(game) == actions
    with make_atari(game, 2, seed=3, num_threads=1) as env:
        assert env.n_actions == actions
        obs0 = env.reset()
        assert obs0.shape == (2, 84, 84, 4) and obs0.dtype == np.uint8
        rng = np.random.default_rng(0)
        prev, changed = obs0, False
        for _ in range(30):
            obs, rew, term, trunc, info = env.step(rng.integers(0, actions, 2))
            assert obs.shape == (2, 84, 84, 4) and obs.dtype == np.uint8
            assert rew.shape == (2,) and rew.dtype == np.float32
            assert term.dtype == bool and trunc.dtype == bool
            assert np.array_equal(info["valid"], ~info["first"])
            for e in np.flatnonzero(~info["first"]):  # stack shifts by one, newest frame last
                assert np.array_equal(obs[e, ..., :3], prev[e, ..., 1:])
            changed |= not np.array_equal(obs[..., -1], obs0[..., -1])
            prev = obs
        assert changed
    with make_atari(game, 2, seed=3, num_threads=1) as twin:
        assert np.array_equal(twin.reset(), obs0)  # same seed, same no-op starts


def test_atari_reward_clipping_truncation_and_returns():
    kw = dict(seed=0, num_threads=1, max_episode_frames=800)  # 200 agent steps
    clipped, raw_env = (
        make_atari("ms_pacman", 2, **kw),
        make_atari("ms_pacman", 2, clip_reward=False, **kw),
    )
    clipped.reset()
    raw_env.reset()
    rng = np.random.default_rng(1)
    raws = []
    for t in range(201):
        a = rng.integers(0, clipped.n_actions, 2)
        _, rc, tc, trc, ic = clipped.step(a)
        _, rr, _, trr, ir = raw_env.step(a)
        np.testing.assert_array_equal(rr, ic["raw_reward"])  # same emulator stream
        np.testing.assert_array_equal(rc, np.clip(rr, -1, 1))
        if t < 200:
            raws.append(rr)
        if t == 199:  # the step limit truncates, not terminates
            assert trc.all() and trr.all() and not tc.any()
            assert ic["episode_done"].all()
            np.testing.assert_array_equal(ic["episode_length"], [200, 200])
            np.testing.assert_allclose(ic["episode_return"], np.sum(raws, axis=0))
        elif t == 200:  # autoreset step: first obs of a new game, no reward
            assert ic["first"].all() and not ic["valid"].any() and not rc.any()
        else:
            assert not ic["episode_done"].any() and ic["valid"].all()
    assert np.max(raws) > 1  # clipping actually did something
    clipped.close()
    raw_env.close()


def test_atari_episodic_life_keeps_game_running():
    with make_atari("breakout", 1, seed=5, num_threads=1, episodic_life=True) as env:
        env.reset()
        rng = np.random.default_rng(2)
        lives_before, life_lost_at = 5, None
        for t in range(400):
            _, _, term, _, info = env.step(rng.integers(0, 4, 1))
            if life_lost_at is not None:
                assert not info["first"][0] and info["lives"][0] == lives_before - 1
                break
            if term[0]:
                assert not info["episode_done"][0]
                life_lost_at = t
            else:
                lives_before = info["lives"][0]
        assert life_lost_at is not None


def test_atari_errors(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="unknown Atari game 'pongg'; valid names: .*pong"):
        check_game("pongg")
    assert check_game("ALE/MsPacman-v5") == "ms_pacman"
    assert check_game("BreakoutNoFrameskip-v4") == "breakout"
    assert {"pong", "breakout"} <= set(atari.installed_games())
    monkeypatch.setenv("ALE_ROMS_DIR", str(tmp_path))
    assert atari.installed_games() == []
    with pytest.raises(RomNotInstalledError, match="ROM for 'pong'.*ALE_ROMS_DIR"):
        check_game("pong")


def test_atari_rejects_bad_actions():
    with pytest.raises(ConfigError, match="sticky"):  # a user's flag: one line, exit 2
        make_atari("pong", 1, sticky=1.5)
    with make_atari("pong", 2, num_threads=1) as env:
        with pytest.raises(ValueError, match="reset"):
            env.step(np.zeros(2, int))
        env.reset()
        with pytest.raises(ValueError, match=r"\[0, 6\)"):
            env.step(np.array([0, 6]))
        with pytest.raises(ValueError, match=r"shape \(2,\)"):
            env.step(np.zeros(3, int))


INFO_KEYS = ("first", "valid", "episode_done", "episode_return", "episode_length", "lives",
             "episode_frame_number", "raw_reward")


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
@pytest.mark.parametrize("game", ["pong", "breakout"])
def test_python_atari_env_matches_the_vector_env(game):
    """Same seeds, no-op starts off: rewards, flags and returns equal; frames equal up to the
    resize's rounding (one grey level at a few pixels), except the last frame of a truncated
    game, where the C++ env returns a frame that matches none of the last four screens."""
    from qrl.envs.atari_python import AtariPyEnv

    kw = dict(seed=3, noop_max=0, max_episode_frames=2_000, episodic_life=True)
    with make_atari(game, 2, num_threads=1, **kw) as vec, AtariPyEnv(game, 2, **kw) as py:
        assert py.n_actions == vec.n_actions
        assert np.array_equal(vec.reset(), py.reset())
        rng = np.random.default_rng(0)
        done = 0
        for _ in range(700):
            a = rng.integers(0, vec.n_actions, 2)
            ov, *rest_v, info_v = vec.step(a)
            op, *rest_p, info_p = py.step(a)
            for x, y in zip(rest_v, rest_p, strict=True):
                assert np.array_equal(x, y)
            for k in INFO_KEYS:
                assert np.array_equal(info_v[k], info_p[k]), k
            diff = np.abs(ov.astype(int) - op)[~rest_v[2]]
            assert diff.max(initial=0) <= 1 and (diff > 0).sum() <= 0.01 * diff.size
            done += info_v["episode_done"].sum()
        assert done >= 1  # the comparison crossed a game's end (truncation at 500 steps)


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_python_atari_state_round_trip_continues_exactly():
    import json

    from qrl.envs.atari_python import AtariPyEnv

    rng = np.random.default_rng(1)
    with AtariPyEnv("breakout", 2, seed=0, sticky=0.25, episodic_life=True) as env:
        env.reset()
        for _ in range(150):
            env.step(rng.integers(0, 4, 2))
        state = json.loads(json.dumps(env.get_state()))  # survives a JSON file
        actions = rng.integers(0, 4, (400, 2))
        ahead = [env.step(a) for a in actions]
    with AtariPyEnv("breakout", 2, seed=9, sticky=0.25, episodic_life=True) as other:
        with pytest.raises(ValueError, match="reset"):
            other.get_state()
        other.reset()
        obs = other.set_state(state)
        assert obs.shape == (2, 84, 84, 4)
        again = [other.step(a) for a in actions]
    assert sum(step[4]["first"].sum() for step in ahead) >= 1  # a new game started meanwhile
    for x, y in zip(ahead, again, strict=True):
        for u, v in zip(x[:4], y[:4], strict=True):
            assert np.array_equal(u, v)
        for k in INFO_KEYS:
            assert np.array_equal(x[4][k], y[4][k])
    with AtariPyEnv("breakout", 3, seed=0) as three, pytest.raises(ValueError, match="games"):
        three.reset()
        three.set_state(state)


# ----------------------------------------------------------------------------- JAX envs


def _rollout(env, params, policy, steps):
    """jit(vmap over keys) of a lax.scan rollout; returns a function of [S] keys."""

    def one(key):
        k0, k1 = jax.random.split(key)
        obs, state = env.reset(k0, params)

        def body(carry, k):
            obs, state = carry
            a = policy(obs, k)
            ts = env.step(k, state, a, params)
            return (ts.obs, ts.state), dict(
                obs=obs, next_obs=ts.next_obs, obs2=ts.obs, r=ts.reward, te=ts.terminated,
                tr=ts.truncated, done=ts.done, episode_return=ts.episode_return,
                episode_length=ts.episode_length)

        return jax.lax.scan(body, (obs, state), jax.random.split(k1, steps))[1]

    return jax.jit(jax.vmap(one))


def _balance(obs, key):
    return (obs[2] + 0.5 * obs[3] > 0).astype(jnp.int32)


def _constant(obs, key):
    return jnp.int32(0)


@pytest.fixture(scope="module")
def keys3():
    return jax.random.split(jax.random.PRNGKey(0), 3)


def test_jax_cartpole_constant_action_terminates(keys3):
    env, params = jax_envs.make_jax_env("CartPole-v1")
    out = jax.tree.map(np.asarray, _rollout(env, params, _constant, 600)(keys3))
    assert out["obs"].shape == (3, 600, 4)
    assert out["te"].sum(axis=1).min() >= 10 and not out["tr"].any()
    done = out["done"]
    np.testing.assert_array_equal(done, out["te"] | out["tr"])
    np.testing.assert_array_equal(out["episode_return"][done], out["episode_length"][done])
    assert out["episode_length"][done].max() < 50 and (out["episode_return"][~done] == 0).all()
    # the final observation is past a threshold; the one after autoreset is a fresh start
    fin = out["next_obs"][done]
    assert ((np.abs(fin[:, 0]) > 2.4) | (np.abs(fin[:, 2]) > 12 * 2 * np.pi / 360)).all()
    assert (np.abs(out["obs2"][done]) <= 0.05).all()
    np.testing.assert_array_equal(out["obs2"][~done], out["next_obs"][~done])
    assert not np.allclose(out["obs"][0, 0], out["obs"][1, 0])  # seeds differ
    # episode lengths agree with counting the steps between dones
    d0 = np.flatnonzero(done[0])
    np.testing.assert_array_equal(out["episode_length"][0][d0], np.diff(np.r_[-1, d0]))


def test_jax_cartpole_truncates_at_500(keys3):
    env, params = jax_envs.make_jax_env("cartpole")
    out = jax.tree.map(np.asarray, _rollout(env, params, _balance, 600)(keys3))
    assert not out["te"].any()
    assert out["tr"].sum() == 3 and out["tr"][:, 499].all()
    np.testing.assert_array_equal(out["episode_return"][:, 499], [500.0] * 3)
    np.testing.assert_array_equal(out["episode_length"][:, 499], [500] * 3)
    # truncated: next_obs is the real last state, obs2 the reset one
    assert (np.abs(out["obs2"][:, 499]) <= 0.05).all()
    assert not np.allclose(out["next_obs"][:, 499], out["obs2"][:, 499])


def test_jax_cartpole_small_step_limit(keys3):
    env, params = jax_envs.make_jax_env("CartPole-v1", max_steps=20)
    out = jax.tree.map(np.asarray, _rollout(env, params, _balance, 100)(keys3))
    assert not out["te"].any()
    np.testing.assert_array_equal(np.flatnonzero(out["tr"][0]), [19, 39, 59, 79, 99])
    assert (out["episode_length"][out["tr"]] == 20).all()


def test_jax_cartpole_matches_gymnasium():
    env, params = jax_envs.make_jax_env("CartPole-v1")
    obs, state = env.reset(jax.random.PRNGKey(7), params)
    ref = gym.make("CartPole-v1").unwrapped
    ref.reset(seed=0)
    ref.state = np.asarray(obs, np.float64)
    actions = [1, 1, 0, 1, 0, 0, 0, 1] + [0] * 30
    step = jax.jit(env.step)
    for t, a in enumerate(actions):
        ts = step(jax.random.PRNGKey(t), state, jnp.int32(a), params)
        nxt, state, r, te, tr = ts.next_obs, ts.state, ts.reward, ts.terminated, ts.truncated
        ref_obs, ref_r, ref_te, _, _ = ref.step(a)
        np.testing.assert_allclose(np.asarray(nxt), ref_obs, atol=1e-4)
        assert bool(te) == ref_te and float(r) == ref_r and not bool(tr)
        if ref_te:
            break
    assert ref_te


def test_minatar_breakout(keys3):
    name = "Breakout-MinAtar"
    assert jax_envs.observation_shape(name) == (10, 10, 4) and jax_envs.n_actions(name) == 3
    env, params = jax_envs.make_jax_env(name)

    def rand(obs, key):
        return jax.random.randint(key, (), 0, 3)

    out = jax.tree.map(np.asarray, _rollout(env, params, rand, 300)(keys3))
    assert out["obs"].shape == (3, 300, 10, 10, 4) and out["obs"].dtype == np.float32
    assert out["te"].any()
    for s in range(3):  # finished-episode returns equal the summed rewards of that episode
        ends = np.flatnonzero(out["done"][s])
        starts = np.r_[0, ends[:-1] + 1]
        sums = [out["r"][s, a : b + 1].sum() for a, b in zip(starts, ends, strict=True)]
        np.testing.assert_allclose(out["episode_return"][s, ends], sums)
    assert out["r"].sum() > 0


def test_jax_env_unknown_name():
    with pytest.raises(ValueError, match="valid names: Asterix-MinAtar, Breakout-MinAtar, "
                                         "CartPole-v1, Freeway-MinAtar, Seaquest-MinAtar, "
                                         "SpaceInvaders-MinAtar"):
        jax_envs.make_jax_env("Pong-misc")
    with pytest.raises(ValueError, match="max_steps"):
        jax_envs.make_jax_env("CartPole-v1", max_steps=0)


# ----------------------------------------------------------------------------- gymnasium


def test_gymnasium_cartpole_state_round_trip_continues_exactly():
    """get_state -> JSON -> set_state in a fresh env (other seed): the same steps follow,
    through terminations, truncations and next-step resets."""
    import json

    acts = np.random.default_rng(0).integers(0, 2, (200, 3))
    with (gymnasium_cartpole.make_cartpole(3, seed=1, max_episode_steps=30) as a,
          gymnasium_cartpole.make_cartpole(3, seed=99, max_episode_steps=30) as b):
        a.reset()
        for t in range(57):
            last = a.step(acts[t])[0]
        np.testing.assert_array_equal(b.set_state(json.loads(json.dumps(a.get_state()))), last)
        resets = 0
        for t in range(57, 200):
            ra, rb = a.step(acts[t]), b.step(acts[t])
            for x, y in zip(ra[:4], rb[:4], strict=True):
                np.testing.assert_array_equal(x, y)
            for k in ra[4]:
                np.testing.assert_array_equal(ra[4][k], rb[4][k])
            resets += int(ra[4]["first"].sum())
        assert resets >= 3
        with pytest.raises(ValueError, match="holds 3 envs"):
            gymnasium_cartpole.make_cartpole(2).set_state(a.get_state())


def test_gymnasium_cartpole():
    with gymnasium_cartpole.make_cartpole(3, seed=0, max_episode_steps=200) as env:
        obs = env.reset()
        assert obs.shape == (3, 4) and obs.dtype == np.float32 and env.n_actions == 2
        lengths, prev_done = [], np.zeros(3, bool)
        for _ in range(40):
            obs, r, te, tr, info = env.step(np.zeros(3, int))
            np.testing.assert_array_equal(info["first"], prev_done)  # next-step autoreset
            assert (r[info["first"]] == 0).all() and (r[info["valid"]] == 1).all()
            assert not tr.any()
            d = info["episode_done"]
            np.testing.assert_array_equal(d, te)
            np.testing.assert_array_equal(info["episode_return"][d], info["episode_length"][d])
            lengths += list(info["episode_length"][d])
            prev_done = d
        assert len(lengths) >= 3 and max(lengths) < 40
        with pytest.raises(ValueError, match=r"\[0, 2\)"):
            env.step(np.full(3, 2))
    with gymnasium_cartpole.make_cartpole(1, max_episode_steps=5) as env:
        env.reset()
        outs = [env.step(np.array([t % 2])) for t in range(6)]
        assert outs[4][3][0] and not outs[4][2][0] and outs[4][4]["episode_length"][0] == 5
        assert outs[5][4]["first"][0]

"""MinAtar games beyond Breakout: the gymnax wrapper per game, `experiments.minatar --game`."""

import json
import sys

import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import minatar
from experiments._cli import guarded
from qrl.envs import jax_envs
from qrl.errors import ConfigError
from qrl.models.classical import make_classical, param_count

# Young & Tian (2019), Table 1 / the MinAtar repository: channels and minimal action sets.
GAMES = {"asterix": ("Asterix-MinAtar", 4, 5), "breakout": ("Breakout-MinAtar", 4, 3),
         "freeway": ("Freeway-MinAtar", 7, 3), "seaquest": ("Seaquest-MinAtar", 10, 6),
         "space_invaders": ("SpaceInvaders-MinAtar", 6, 4)}
STEPS = 40


# The three costliest programs to compile run with the slow tests; every game's shapes and
# resets are checked in the fast suite below.
FAST = ("breakout", "space_invaders")
JIT_GAMES = [g if g in FAST else pytest.param(g, marks=pytest.mark.slow) for g in sorted(GAMES)]


@pytest.mark.parametrize("game", sorted(GAMES))
def test_game_shapes_and_reset_are_gymnax_own(game):
    gid, channels, actions = GAMES[game]
    assert jax_envs.minatar_id(game) == gid
    assert jax_envs.observation_shape(gid) == (10, 10, channels)
    assert jax_envs.n_actions(gid) == actions
    env, params = jax_envs.make_jax_env(gid)
    assert env.observation_shape == (10, 10, channels) and env.n_actions == actions
    ref, ref_params = gymnax.make(gid)
    assert ref.observation_space(ref_params).shape == (10, 10, channels)
    key = jax.random.PRNGKey(5)
    obs, state = env.reset(key, params)
    ref_obs, _ = ref.reset_env(key, ref_params)
    assert obs.shape == (10, 10, channels) and obs.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(obs), np.asarray(ref_obs, np.float32))
    assert int(state.episode_length) == 0 and float(state.episode_return) == 0.0


@pytest.mark.parametrize("game", JIT_GAMES)
def test_game_steps_under_jit_like_gymnax_itself(game):
    gid, channels, actions = GAMES[game]
    env, params = jax_envs.make_jax_env(gid)
    ref, ref_params = gymnax.make(gid)

    @jax.jit
    def both(key):
        _, state = env.reset(key, params)

        def body(state, k):
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (), 0, actions)
            ts = env.step(ks, state, a, params)
            # gymnax itself, from the same state with the key the wrapper says it steps with
            o, _, r, te, _ = ref.step_env(jax.random.split(ks)[0], state.env_state, a,
                                          ref_params)
            return ts.state, (ts.next_obs, o, ts.reward, r, ts.terminated, te, ts.done,
                              ts.episode_return)

        return jax.lax.scan(body, state, jax.random.split(key, STEPS))[1]

    nxt, ref_nxt, r, ref_r, te, ref_te, done, ep_ret = jax.tree.map(
        np.asarray, both(jax.random.PRNGKey(3)))
    assert nxt.shape == (STEPS, 10, 10, channels) and nxt.dtype == np.float32
    np.testing.assert_array_equal(nxt, np.asarray(ref_nxt, np.float32))
    np.testing.assert_array_equal(r, np.asarray(ref_r, np.float32))
    np.testing.assert_array_equal(te, np.asarray(ref_te, bool))
    assert nxt.any(axis=(1, 2, 3)).all()  # every frame shows something
    # the return of each finished episode is the sum of its rewards (hand-summed here)
    start = 0
    for t in np.flatnonzero(done):
        assert ep_ret[t] == pytest.approx(r[start:t + 1].sum())
        start = t + 1


@pytest.mark.parametrize("spelling", ["SpaceInvaders", "space-invaders", "Space_Invaders",
                                      "MinAtar/SpaceInvaders", "spaceinvaders-minatar"])
def test_game_spellings(spelling):
    assert jax_envs.minatar_id(spelling) == "SpaceInvaders-MinAtar"


@pytest.mark.parametrize("bad", ["pong", "cartpole", "", "breakout2"])
def test_unknown_game_is_a_config_error_listing_the_games(bad):
    with pytest.raises(ConfigError, match="valid games: asterix, breakout, freeway, seaquest, "
                                          "space_invaders"):
        jax_envs.minatar_id(bad)


def test_a_game_gymnax_does_not_register_is_a_config_error(monkeypatch):
    monkeypatch.setattr(gymnax, "registered_envs",
                        [g for g in gymnax.registered_envs if g != "Seaquest-MinAtar"])
    jax_envs._gymnax.cache_clear()
    jax_envs._spec.cache_clear()
    try:
        with pytest.raises(ConfigError, match="Seaquest-MinAtar is not available"):
            jax_envs.n_actions("seaquest")
    finally:
        jax_envs._gymnax.cache_clear()
        jax_envs._spec.cache_clear()


def test_a_game_gymnax_cannot_step_is_a_config_error(monkeypatch):
    env, params = gymnax.make("Freeway-MinAtar")

    class Stub(type(env)):
        def step_env(self, key, state, action, params):
            return state["oxygen"]  # what an unfinished port does: dict access on a dataclass

    monkeypatch.setattr(gymnax, "make", lambda gid: (Stub(), params))
    jax_envs._gymnax.cache_clear()
    jax_envs._spec.cache_clear()
    try:
        with pytest.raises(ConfigError, match="cannot run Freeway-MinAtar.*TypeError"):
            jax_envs.make_jax_env("freeway")
    finally:
        jax_envs._gymnax.cache_clear()
        jax_envs._spec.cache_clear()


def _cli(monkeypatch, capsys, *args):
    monkeypatch.setattr(sys, "argv", ["python -m experiments.minatar", *args])
    with pytest.raises(SystemExit) as exit_info:
        guarded(minatar.main)
    return exit_info.value.code, capsys.readouterr()


def test_cli_rejects_an_unknown_game(monkeypatch, capsys, tmp_path):
    code, out = _cli(monkeypatch, capsys, "--game", "pong", "--out", str(tmp_path / "r"))
    assert code == 2
    lines = [line for line in out.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "unknown MinAtar game 'pong'" in lines[0]
    assert "space_invaders" in lines[0]
    assert not (tmp_path / "r").exists()


def test_cli_game_reaches_the_run_config(monkeypatch, capsys, tmp_path):
    import qrl.train.runner as runner

    seen = {}

    def fake_run(config, out, resume=False, **kwargs):
        seen["config"], seen["out"] = config, out
        return {"finished": True}

    monkeypatch.setattr(runner, "run", fake_run)
    code, _ = _cli(monkeypatch, capsys, "--game", "Freeway", "--variant", "C5D", "--steps",
                   "3000", "--buffer-size", "3000", "--epsilon-steps", "1500",
                   "--out", str(tmp_path / "fw"))
    config = seen["config"]
    assert code == 0 and seen["out"] == tmp_path / "fw"
    assert config.env.name == "Freeway-MinAtar" and config.model.variant == "C5D"
    assert config.agent.buffer_size == 3000 and config.agent.epsilon_duration == 1500
    assert config.total_frames == 3000
    # the defaults stay those of the Breakout runs reported in the README
    code, _ = _cli(monkeypatch, capsys, "--out", str(tmp_path / "b"))
    config = seen["config"]
    assert config.env.name == "Breakout-MinAtar"
    assert config.agent == minatar.MINATAR_AGENT and config.total_frames == 60_000


@pytest.mark.slow
def test_cli_game_run_end_to_end_writes_the_game(monkeypatch, capsys, tmp_path):
    out_dir = tmp_path / "si"
    code, out = _cli(monkeypatch, capsys, "--game", "space-invaders", "--variant",
                     "minatar-small", "--steps", "200", "--seeds", "1", "--envs", "2",
                     "--chunk", "50", "--eval-every", "200", "--no-tensorboard",
                     "--out", str(out_dir))
    assert code == 0
    config = json.loads((out_dir / "config.json").read_text())
    assert config["env"]["name"] == "SpaceInvaders-MinAtar"
    assert config["model"]["variant"] == "minatar-small"
    results = json.loads(out.out.strip().splitlines()[-1])
    assert results["finished"] and results["frames"] == 200
    assert results["env"] == "SpaceInvaders-MinAtar"


def test_default_game_is_breakout():
    args = minatar.parser().parse_args([])
    assert jax_envs.minatar_id(args.game) == "Breakout-MinAtar"


@pytest.mark.parametrize(("channels", "actions"), [(4, 3), (10, 6)])
def test_minatar_small_parameter_count(channels, actions):
    net = make_classical("minatar-small", (10, 10, channels), actions)
    params = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, 10, 10, channels)))
    # by hand: conv 3x3 c->16 (10x10 -> 8x8), conv 4x4 16->16 stride 2 (8x8 -> 3x3),
    # dense 144->32, dense 32->A
    expected = (9 * channels * 16 + 16) + (16 * 16 * 16 + 16) + (144 * 32 + 32) \
        + (32 * actions + actions)
    assert param_count(params) == expected
    assert 5_000 < expected < 20_000


def _fake_run(root, game_id, variant, last100, final):
    folder = root / f"{game_id}-{variant}"
    (folder / "metrics").mkdir(parents=True)
    config = {"env": {"name": game_id, "backend": "jax"}, "model": {"variant": variant},
              "agent": {}, "total_frames": 500}
    (folder / "config.json").write_text(json.dumps(config))
    lines = [json.dumps({"kind": "train", "frames": 100 * (i + 1), "episode_return": float(i)})
             for i in range(5)]
    for seed in range(len(last100)):
        (folder / "metrics" / f"seed{seed}.jsonl").write_text("\n".join(lines) + "\n")
    (folder / "results.json").write_text(json.dumps(
        {"finished": True, "wall_s": 120.0, "mean_last100_return": last100,
         "final_eval_return": final}))


def test_runs_of_different_games_are_told_apart_and_tabled(tmp_path):
    from qrl.analysis.figures import other_games
    from qrl.analysis.minatar_games import game_rows, markdown
    from qrl.train.runs import find_runs, pick_runs

    _fake_run(tmp_path, "Breakout-MinAtar", "minatar-small", [1.0, 2.0, 6.0], [3.0, 4.0, 5.0])
    _fake_run(tmp_path, "SpaceInvaders-MinAtar", "minatar-small", [10.0, 20.0, 30.0],
              [1.0, 1.0, 4.0])
    notes: list[str] = []
    chosen = pick_runs(find_runs(tmp_path), notes)
    assert not notes
    assert {k[:2] for k in chosen} == {("minatar-small", "minatar-breakout"),
                                       ("minatar-small", "minatar-spaceinvaders")}
    assert sorted(spec.name for spec in other_games(chosen)) == [
        "minatar-breakout", "minatar-spaceinvaders"]
    rows, notes = game_rows(tmp_path)
    assert [(r.game, r.variant) for r in rows] == [("breakout", "minatar-small"),
                                                   ("spaceinvaders", "minatar-small")]
    # Conv 3x3 4->16, Conv 4x4 16->16, Dense 144->32, Dense 32->3 (by hand)
    assert rows[0].params == 592 + 4112 + 4640 + 99 and rows[0].encoder_params is None
    table = markdown(rows)
    # returns 0..4 in every seed: the first 10 episodes are all 5, their mean 2.0
    assert "| breakout | minatar-small | 9,443 | 500 | 2.0 min | 2.00 | 1.00, 2.00, 6.00 | " \
        "3.00 |" in table
    assert "| 3.0, 4.0, 5.0 | 4.0 |" in table and "| 1.0, 1.0, 4.0 | 2.0 |" in table

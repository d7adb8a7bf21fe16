"""Hyper-parameters as a vmapped axis (qrl/train/hyper_axis.py): a grid of (value, seed)
pairs in one process trains as independent runs of each value with the same seeds."""

import dataclasses
import json

import numpy as np
import pytest

from qrl.agents.config import DDQNConfig
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.hyper_axis import grid_rows
from qrl.train.runner import run

AGENT = DDQNConfig(buffer_size=2_000, train_freq=1, learning_starts=100, target_period=50,
                   epsilon_schedule="linear", epsilon_duration=500, frame_skip=1,
                   lr_schedule="constant", batch_size=16)


def config(**kw):
    base = dict(env=EnvConfig("CartPole-v1", "jax"), model=ModelConfig(variant="mlp"),
                agent=AGENT, seeds=2, total_frames=600, chunk_steps=100,
                eval_every_frames=300, eval_episodes=2, eval_max_steps=50,
                checkpoint_every_chunks=3, tensorboard=False)
    return RunConfig(**(base | kw))


def records(out, k):
    rows = []
    for line in (out / "metrics" / f"seed{k}.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rec.pop("fps", None)  # wall time
        rows.append(rec)
    return rows


def assert_same_records(a, b, rtol=1e-3):
    """Episodes, frames and returns equal; losses, Q and lr equal up to float rounding.

    Where they part: XLA's batched matmuls over 8 pairs and over 2 seeds round differently,
    ~3e-5 relative in the TD loss by frame 757 of a 1,200-frame run of this config, and by
    frame ~920 one greedy action flipped and that pair's episodes went their own way. So the
    runs here are 600 frames (500 updates), where every record agrees."""
    assert len(a) == len(b) and a
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for key in ra:
            if isinstance(ra[key], float) and key != "episode_return":
                assert np.isclose(ra[key], rb[key], rtol=rtol, atol=1e-6), (key, ra, rb)
            else:
                assert ra[key] == rb[key], (key, ra, rb)


def test_grid_rows_order_and_config_json(tmp_path):
    c = config(grid_learning_rate=(1e-3, 1e-4), grid_reward_scale=(1.0, 10.0), seeds=2)
    assert c.pairs == 8
    rows = grid_rows(c)
    assert [(r["lr"], r["reward_scale"], r["seed"]) for r in rows[:5]] == [
        (1e-3, 1.0, 0), (1e-3, 1.0, 1), (1e-3, 10.0, 0), (1e-3, 10.0, 1), (1e-4, 1.0, 0)]
    c.save(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["grid"][7] == {"pair": 7, "lr": 1e-4, "reward_scale": 10.0, "seed": 1}
    assert RunConfig.load(tmp_path) == c
    plain = config()
    plain.save(tmp_path / "plain")
    assert "grid" not in json.loads((tmp_path / "plain" / "config.json").read_text())
    with pytest.raises(ConfigError, match="constant"):
        config(grid_learning_rate=(1e-3, 1e-4),
               agent=dataclasses.replace(AGENT, lr_schedule="linear"),
               ).check()


@pytest.mark.slow  # two short trainings: ~30 s alone, ~95 s on the loaded 2-core machine
def test_lr_grid_equals_an_independent_run(tmp_path):
    grid = config(grid_learning_rate=(3e-3, 3e-4))
    run(grid, tmp_path / "grid")
    alone = config(agent=dataclasses.replace(AGENT, learning_rate=3e-4))
    run(alone, tmp_path / "alone")
    for seed in range(2):  # pairs 2, 3 are lr 3e-4 with seeds 0, 1
        assert_same_records(records(tmp_path / "grid", 2 + seed), records(tmp_path / "alone",
                                                                           seed))
    assert records(tmp_path / "grid", 0) != records(tmp_path / "grid", 2)
    results = json.loads((tmp_path / "grid" / "results.json").read_text())
    assert results["seeds"] == 2 and results["pairs"] == 4
    assert len(results["final_eval_return"]) == 4


@pytest.mark.slow  # five short trainings, ~1.5 min
def test_lr_and_reward_scale_grid_equals_independent_runs(tmp_path):
    lrs, scales = (3e-3, 3e-4), (1.0, 10.0)
    grid = config(grid_learning_rate=lrs, grid_reward_scale=scales)
    run(grid, tmp_path / "grid")
    k = 0
    for lr in lrs:
        for rs in scales:
            alone = config(agent=dataclasses.replace(AGENT, learning_rate=lr, reward_scale=rs))
            out = tmp_path / f"lr{lr}-rs{rs}"
            run(alone, out)
            for seed in range(grid.seeds):
                got = records(tmp_path / "grid", k)
                assert_same_records(got, records(out, seed))
                lr_logged = [r["lr"] for r in got if r.get("lr") is not None]
                assert lr_logged and np.allclose(lr_logged, lr)
                k += 1
    # the values matter: the pairs of different values did not learn alike
    assert records(tmp_path / "grid", 0) != records(tmp_path / "grid", 2)
    assert records(tmp_path / "grid", 0) != records(tmp_path / "grid", 4)


def test_cli_values_become_the_grid():
    from experiments.cartpole import config_from_args, parser

    c = config_from_args(parser().parse_args(["--lr", "1e-3", "3e-4", "1e-4",
                                              "--reward-scale", "1", "10", "--seeds", "5"]))
    assert c.grid_learning_rate == (1e-3, 3e-4, 1e-4) and c.grid_reward_scale == (1.0, 10.0)
    assert c.pairs == 30 and c.agent.learning_rate == 1e-3
    one = config_from_args(parser().parse_args(["--lr", "3e-4", "--reward-scale", "10"]))
    assert one.grid_learning_rate == () and one.grid_reward_scale == () and one.pairs == one.seeds
    assert (one.agent.learning_rate, one.agent.reward_scale) == (3e-4, 10.0)
    from experiments.minatar import config_from_args as minatar_config
    from experiments.minatar import parser as minatar_parser

    m = minatar_config(minatar_parser().parse_args(["--lr", "1e-3", "1e-4", "--arch",
                                                    "reupload", "--variant", "C4D"]))
    assert m.pairs == 2 * m.seeds and m.model.arch == "reupload"


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_each_pair_trains_with_the_values_its_record_names():
    """Fast: every (value, seed) pair's first update is checked against hand-computed
    numbers, not the code's own bookkeeping. Adam's first step moves each parameter by
    lr * g / (|g| + eps), so the largest move is the pair's learning rate; with every
    transition terminal the TD target is reward * scale, so the MSE loss is
    mean((Q(s, a) - r * scale)^2) from the parameters before it. Plants this caught: the
    grid values handed to the pairs in the wrong order (`pair_hypers` indexing values by
    k % len(values)); the traced reward scale dropped in `make_update` (and not started from
    the pair's value by `make_optimizer`); a pair's seed index taken as k // values."""
    import jax
    import jax.numpy as jnp

    from qrl.agents.dqn import Drawn, LearnStats, make_agent
    from qrl.agents.transition_buffer import Transition
    from qrl.models.qnetwork import make_q_network
    from qrl.train.jax_loop import init_pairs

    lrs, scales, seeds = (3e-3, 1e-3, 3e-4), (1.0, 10.0), 2
    c = config(grid_learning_rate=lrs, grid_reward_scale=scales, seeds=seeds, seed=7,
               env=EnvConfig("CartPole-v1", "jax", num_envs=1))
    want = [(lrs[k // (len(scales) * seeds)], scales[(k // seeds) % len(scales)], k % seeds)
            for k in range(len(lrs) * len(scales) * seeds)]
    assert [(r["lr"], r["reward_scale"], r["seed"]) for r in grid_rows(c)] == want

    net = make_q_network(c.model, (4,), 2)
    agent = make_agent(c.agent, net, (4,), 1, traced=True)
    state = init_pairs(agent.init, c)
    B = c.agent.batch_size
    rng = np.random.default_rng(0)
    batch = Transition(jnp.asarray(rng.normal(size=(1, B, 4)), jnp.float32),
                       jnp.asarray(rng.integers(0, 2, (1, B)), jnp.int32),
                       jnp.asarray(rng.uniform(0.5, 1.5, (1, B)), jnp.float32),
                       jnp.asarray(rng.normal(size=(1, B, 4)), jnp.float32),
                       jnp.ones((1, B), bool), jnp.zeros((1, B), bool))
    drawn = Drawn(batch, jnp.zeros((1, 2), jnp.uint32), None, jnp.ones(1, bool))
    train, _, stats = jax.vmap(agent.learn_drawn, in_axes=(0, 0, 0, None))(
        state.train, state.key, jax.vmap(lambda _: LearnStats.zeros())(state.key), drawn)
    for k, (lr, scale, seed) in enumerate(want):
        before = jax.tree.map(lambda x, k=k: x[k], state.train.params)
        alone = agent.init(jax.random.fold_in(jax.random.PRNGKey(7), seed)).train.params
        assert all(np.array_equal(a, b) for a, b in zip(
            jax.tree.leaves(before), jax.tree.leaves(alone), strict=True)), k
        after = jax.tree.map(lambda x, k=k: x[k], train.params)
        step = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                   for a, b in zip(jax.tree.leaves(after), jax.tree.leaves(before), strict=True))
        assert np.isclose(step, lr, rtol=1e-3), (k, step, lr)
        q = np.asarray(net.apply(before, batch.obs[0]))
        q_sa = q[np.arange(B), np.asarray(batch.action[0])]
        loss = np.mean((q_sa - np.asarray(batch.reward[0]) * scale) ** 2)
        assert np.isclose(float(stats.loss[k]), loss, rtol=1e-4), (k, stats.loss[k], loss)
        assert np.isclose(float(stats.lr[k]), lr, rtol=1e-6), k

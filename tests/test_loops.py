"""Both loops at loop level on tiny configs: when learning starts, updates per transition
for any --envs, the target-copy period, per-episode epsilon, evaluation epsilon and
isolation, exact budgets, what td_loss / mean_q / lr average over."""

import dataclasses
import json
import os
import subprocess
import sys

import chex
import jax
import numpy as np
import pytest

from qrl.agents.config import DDQNConfig
from qrl.agents.schedules import updates_due
from qrl.models.qnetwork import ModelConfig
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.runner import run

AGENT = DDQNConfig(buffer_size=2_000, batch_size=8, train_freq=4, learning_starts=20,
                   target_period=3, epsilon_schedule="linear", epsilon_duration=200,
                   frame_skip=1, lr_schedule="constant")
BACKENDS = ["jax", "gymnasium"]


def config(backend="jax", envs=1, **kw):
    base = dict(env=EnvConfig("CartPole-v1", backend, num_envs=envs),
                model=ModelConfig(variant="mlp"), agent=AGENT, seeds=2, total_frames=400,
                chunk_steps=50, eval_every_frames=0, eval_episodes=2, eval_max_steps=30,
                tensorboard=False, checkpoint_minutes=0.0)
    return RunConfig(**(base | kw))


def stepper(cfg):
    if cfg.env.backend == "jax":
        from qrl.train.jax_loop import JaxStepper

        return JaxStepper(cfg)
    from qrl.train.host_loop import HostStepper

    return HostStepper(cfg)


def agent_state(s):
    return s.state.agent if hasattr(s.state, "agent") else s.state


def records(out, seed=0, kind="train"):
    lines = (out / "metrics" / f"seed{seed}.jsonl").read_text().splitlines()
    return [r for r in map(json.loads, lines) if r["kind"] == kind]


def equal(p, q) -> bool:
    """Bit for bit at XLA's default optimisation; within float rounding when the tests run
    at LLVM level 0 (tests/conftest.py), where XLA computes the updated parameters in two
    fusions whose roundings can differ by an ulp (the copy itself is still a copy)."""
    if "--xla_backend_optimization_level=0" in os.environ.get("XLA_FLAGS", ""):
        return bool(np.allclose(p, q, rtol=1e-6, atol=1e-7))
    return bool(np.array_equal(p, q))


@pytest.mark.parametrize("backend,envs", [  # make test: one case per backend (CI time)
    pytest.param("jax", 1, marks=pytest.mark.slow), ("jax", 3),
    pytest.param("jax", 6, marks=pytest.mark.slow),
    pytest.param("gymnasium", 1, marks=pytest.mark.slow), ("gymnasium", 3)])
def test_learning_start_updates_per_transition_and_target_period(backend, envs):
    cfg = config(backend, envs)
    s = stepper(cfg)
    want, seen = 0, []
    for t in range(1, 41):
        s.advance(t - 1, 1)
        a = agent_state(s)
        want += int(updates_due(t, envs, 4, 20))
        done = np.asarray(a.train.step)
        assert (done == want).all(), f"step {t}: {done} updates, expected {want}"
        same = all(equal(p, q) for p, q in zip(
            jax.tree.leaves(a.train.params), jax.tree.leaves(a.train.target_params),
            strict=True))
        seen.append((want, same))
    first = next(t for t in range(1, 41) if t * envs >= 20 and updates_due(t, envs, 4, 20))
    assert all(w == 0 for w, _ in seen[:first - 1]) and seen[first - 1][0] > 0
    # the target network equals the online one exactly when the updates are a multiple of 3
    for w, same in seen:
        assert same == (w % 3 == 0), (w, same)


@pytest.mark.parametrize("envs", [3, pytest.param(6, marks=pytest.mark.slow)])
def test_replay_ratio_is_one_update_per_train_freq_transitions(envs):
    s = stepper(config("jax", envs, agent=dataclasses.replace(AGENT, learning_starts=0)))
    s.advance(0, 40)
    # one update per 4 transitions from the first step the buffer holds a batch (8)
    want = sum(int(updates_due(t, envs, 4, 0)) for t in range(1, 41) if t * envs >= 8)
    assert want >= 40 * envs // 4 - 2
    assert (np.asarray(agent_state(s).train.step) == want).all()


@pytest.mark.parametrize("backend", [pytest.param("jax", marks=pytest.mark.slow), "gymnasium"])
def test_budget_is_exact(tmp_path, backend):
    envs = 4 if backend == "jax" else 1
    cfg = config(backend, envs, total_frames=600, chunk_steps=100)  # 150 or 600 steps
    results = run(cfg, tmp_path / "r")
    assert results["frames"] == 600
    assert max(r["frames"] for r in records(tmp_path / "r")) <= 600
    from qrl.train.checkpoint import Checkpoints

    steps = 600 // envs
    assert Checkpoints(tmp_path / "r" / "checkpoints").latest() == steps
    if backend == "jax":  # every env step stored one transition
        from qrl.train.jax_loop import JaxStepper

        s = JaxStepper(cfg)
        s.advance(0, 100)
        s.advance(100, 50)
        assert (np.asarray(s.state.agent.buffer.size) == 600).all()


@pytest.mark.parametrize("backend", [pytest.param("jax", marks=pytest.mark.slow), "gymnasium"])
def test_epsilon_decays_per_finished_episode(tmp_path, backend):
    agent = dataclasses.replace(AGENT, epsilon_schedule="multiplicative", epsilon_decay=0.8,
                                epsilon_end=0.05)
    run(config(backend, agent=agent, total_frames=300), tmp_path / "r")
    for seed in (0, 1):
        train = records(tmp_path / "r", seed)
        assert len(train) >= 5
        for r in train:  # the n-th episode acted at 0.8 ** (n - 1), floored
            assert r["epsilon"] == pytest.approx(max(0.8 ** (r["episode"] - 1), 0.05), rel=1e-5)


@pytest.mark.parametrize("backend", ["jax", pytest.param("gymnasium", marks=pytest.mark.slow)])
def test_stats_average_the_updates_since_the_previous_episode(tmp_path, backend):
    """td_loss / mean_q / lr of an episode average the `updates` done since the seed's
    previous episode ended: over a run they add up to all updates, none counted twice."""
    cfg = config(backend, total_frames=300, chunk_steps=300)
    s = stepper(cfg)
    result = s.advance(0, 300)
    a = agent_state(s)
    for seed in (0, 1):
        logged = sum(ep.stats["updates"] for ep in result.episodes if ep.seed == seed)
        pending = int(np.asarray(a.stats.updates)[seed])
        assert logged + pending == int(np.asarray(a.train.step)[seed]) > 0
        assert all((ep.stats["td_loss"] is None) == (ep.stats["updates"] == 0)
                   for ep in result.episodes)


@pytest.mark.parametrize("backend", [pytest.param("jax", marks=pytest.mark.slow), "gymnasium"])
def test_evaluation_acts_at_eval_epsilon_and_leaves_training_alone(backend):
    agent = dataclasses.replace(AGENT, epsilon_start=0.0, epsilon_end=0.0, eval_epsilon=1.0)
    s = stepper(config(backend, agent=agent))
    before = s.evaluate(123)
    s.advance(0, 60)  # the parameters change
    state = jax.device_get(s.state)
    again = s.evaluate(123)
    # at eval_epsilon 1 every action is random: the returns cannot depend on the parameters
    np.testing.assert_array_equal(before, again)
    chex.assert_trees_all_equal(state, jax.device_get(s.state))  # buffers, keys untouched
    greedy = stepper(config(backend, agent=dataclasses.replace(agent, eval_epsilon=0.0)))
    assert not np.array_equal(greedy.evaluate(123), before)


@pytest.mark.slow  # out of make test (CI time): ~30 s per backend
@pytest.mark.parametrize("backend", BACKENDS)
def test_evaluations_do_not_change_training(tmp_path, backend):
    run(config(backend, total_frames=300), tmp_path / "a")
    run(config(backend, total_frames=300, eval_every_frames=50), tmp_path / "b")
    strip = [{k: v for k, v in r.items() if k != "fps"} for r in records(tmp_path / "a")]
    assert strip == [{k: v for k, v in r.items() if k != "fps"} for r in records(tmp_path / "b")]
    assert len(records(tmp_path / "b", kind="eval")) == 7  # 50..300 and the final one


def test_host_evaluation_counts_unfinished_episodes():
    s = stepper(config("gymnasium", eval_max_steps=5))  # CartPole episodes last 8+ steps
    np.testing.assert_array_equal(s.evaluate(0), np.full((2, 2), 5.0))


@pytest.mark.slow  # out of make test (CI time): a whole run in a subprocess
def test_jax_path_never_imports_ale_py(tmp_path):
    code = ("import sys; sys.path.insert(0, 'tests'); import qrl.envs; "
            "from test_loops import config; from qrl.train.runner import run; "
            f"run(config('jax', total_frames=100), __import__('pathlib').Path({str(tmp_path)!r}) "
            "/ 'r'); from qrl.train.host_loop import HostStepper; HostStepper(config("
            "'gymnasium')); print('ale_py' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=900)  # ~30 s alone; generous for a loaded machine
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().splitlines()[-1] == "False"


def _buffer_pointers(s) -> list[int]:
    return [x.unsafe_buffer_pointer() for x in jax.tree.leaves(agent_state(s).buffer)]


def test_host_steps_never_copy_the_replay_buffer():
    """Every per-step call (act, store, learn, the stats reset at an episode's end) keeps
    the buffer where it is: a jitted call that took the whole state without donating it
    copied the buffer once per finished episode (seconds and 2x the memory on Atari)."""
    s = stepper(config("gymnasium", envs=2))
    s.advance(0, 1)  # the first store allocates the donated buffer's final home
    before = _buffer_pointers(s)
    found = s.advance(1, 60)  # CartPole episodes end within 60 random steps
    assert found.episodes, "no episode finished: the stats reset was not exercised"
    assert _buffer_pointers(s) == before


@pytest.mark.parametrize("axis", ["unroll", pytest.param("map", marks=pytest.mark.slow)])
def test_host_seed_by_seed_updates_equal_the_batched_ones(axis):
    """`--seed-axis unroll/map` (seeds one by one: batches drawn ahead over all seeds, updates
    gated by a select) train exactly as `vmap` (agent.learn: sample and update inside a
    cond), with 6 envs and train_freq 4 so that a call is due 1 or 2 updates of 2."""
    runs = {}
    for mode in ("vmap", axis):
        s = stepper(config("gymnasium", envs=6, seed_axis=mode))
        s.advance(0, 12)
        runs[mode] = s.state
    assert int(runs["vmap"].stats.updates.sum()) > 0
    chex.assert_trees_all_close(runs[axis].train.params, runs["vmap"].train.params, atol=1e-6)
    np.testing.assert_array_equal(runs[axis].key, runs["vmap"].key)
    np.testing.assert_array_equal(runs[axis].stats.updates, runs["vmap"].stats.updates)

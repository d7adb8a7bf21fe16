"""Training loops end to end: metrics, resume equality, NaN stops, CLI errors."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from experiments import atari, cartpole, minatar
from qrl.agents.config import DDQNConfig
from qrl.models.qnetwork import ModelConfig, resolve_model
from qrl.train.checkpoint import Checkpoints
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.control import Diverged, Interrupted
from qrl.train.runner import run

from conftest import main_exit

AGENT = DDQNConfig(buffer_size=2_000, train_freq=1, learning_starts=100, target_period=50,
                   epsilon_schedule="linear", epsilon_duration=500, frame_skip=1,
                   lr_schedule="constant")


def cartpole_config(variant="mlp", **kw):
    base = dict(env=EnvConfig("CartPole-v1", "jax"), model=ModelConfig(variant=variant),
                agent=AGENT, seeds=2, total_frames=600, chunk_steps=100,
                eval_every_frames=300, eval_episodes=2, eval_max_steps=50,
                checkpoint_every_chunks=2, tensorboard=False)
    return RunConfig(**(base | kw))


def read_metrics(out, seeds):
    rows = []
    for k in range(seeds):
        for line in (out / "metrics" / f"seed{k}.jsonl").read_text().splitlines():
            rec = json.loads(line)
            rec.pop("fps", None)
            rows.append((k, rec))
    return rows


def check_resume_equals_uninterrupted(tmp_path, config):
    full = tmp_path / "full"
    results_full = run(config, full)
    part = tmp_path / "part"
    with pytest.raises(Interrupted):
        run(config, part, stop_after_chunks=3)
    assert Checkpoints(part / "checkpoints").latest() == 3 * config.chunk_steps
    assert not (part / "results.json").exists()
    results_part = run(config, part, resume=True)
    assert read_metrics(full, config.seeds) == read_metrics(part, config.seeds)
    assert results_full["final_eval_return"] == results_part["final_eval_return"]
    assert results_full["mean_last100_return"] == results_part["mean_last100_return"]
    return results_full


def test_cartpole_run_writes_metrics_and_resumes_exactly(tmp_path):
    config = cartpole_config()
    results = check_resume_equals_uninterrupted(tmp_path, config)
    assert results["finished"] and results["frames"] == 600
    rows = read_metrics(tmp_path / "full", 2)
    train = [r for _, r in rows if r["kind"] == "train"]
    evals = [r for _, r in rows if r["kind"] == "eval"]
    assert train and len(evals) == 2 * 3  # frames 300, 600 and the final one, per seed
    assert {"frames", "episode_return", "td_loss", "mean_q", "epsilon", "lr"} <= set(train[-1])
    assert train[-1]["td_loss"] is not None
    # the two seeds are independent
    seed0 = [r["episode_return"] for k, r in rows if k == 0 and r["kind"] == "train"]
    seed1 = [r["episode_return"] for k, r in rows if k == 1 and r["kind"] == "train"]
    assert seed0 != seed1
    saved = RunConfig.load(tmp_path / "full")
    assert saved == dataclasses.replace(config, model=resolve_model(config.model))  # as ran


@pytest.mark.slow
def test_hybrid_cartpole_resume_equals_uninterrupted(tmp_path):
    check_resume_equals_uninterrupted(tmp_path, cartpole_config("D5D", total_frames=400))


@pytest.mark.slow
def test_pqc_cleanqrl_resume_equals_uninterrupted(tmp_path):
    """The pure quantum Q-network under CleanQRL's agent (DQN target, a copy every update,
    Adam rates per group: the split optimizer state is checkpointed and restored too)."""
    from experiments.cartpole import CLEANQRL_AGENT

    agent = dataclasses.replace(CLEANQRL_AGENT, learning_starts=100, epsilon_duration=200)
    check_resume_equals_uninterrupted(tmp_path, cartpole_config(
        "pqc", model=ModelConfig(variant="pqc", arch="pqc", qubits=4, layers=2,
                                 input_scaling=True, output_scaling=True),
        agent=agent, env=EnvConfig("CartPole-v1", "jax", num_envs=1), total_frames=400))


@pytest.mark.slow  # CI time; test_crash_resume's NaN-stop tests stay fast
def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path):
    agent = dataclasses.replace(AGENT, learning_rate=1e30, learning_starts=250)  # inf is refused
    config = cartpole_config(agent=agent, checkpoint_every_chunks=1)
    with pytest.raises(Diverged, match="NaN"):
        run(config, tmp_path / "nan")
    ckpt = Checkpoints(tmp_path / "nan" / "checkpoints")
    latest = ckpt.latest()
    assert latest == 200  # chunks 1 and 2 had no update; chunk 3 diverged
    state, meta = ckpt.restore(ckpt_like(config), latest)
    import jax

    leaves = jax.tree.leaves(state.agent.train.params)
    assert all(np.isfinite(np.asarray(x)).all() for x in leaves)


def ckpt_like(config):
    import jax

    from qrl.train.jax_loop import JaxStepper

    return jax.eval_shape(lambda: JaxStepper(config).state)


def test_corrupt_checkpoint_gives_one_clear_error(tmp_path):
    config = cartpole_config(total_frames=200)
    run(config, tmp_path / "r")
    step_dir = next(p for p in (tmp_path / "r" / "checkpoints").iterdir() if p.name.isdigit())
    for f in step_dir.rglob("*"):
        if f.is_file() and f.stat().st_size > 0:
            f.write_bytes(b"garbage")
    (tmp_path / "r" / "results.json").unlink()  # a finished run's --resume does nothing
    with pytest.raises(ValueError, match="cannot be read"):
        run(config, tmp_path / "r", resume=True)


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_atari_smoke_run(tmp_path):
    from experiments.atari import config_from_args, parser

    args = parser().parse_args(["--variant", "classical-small", "--game", "breakout",
                                "--seeds", "2", "--frames", "1600", "--eval-episodes", "1",
                                "--eval-max-steps", "50", "--no-tensorboard"])
    config = config_from_args(args)
    assert config.agent.learning_starts < 400  # scaled down for a short run
    results = run(config, tmp_path / "atari")
    assert results["finished"] and results["frames"] == 1600
    rows = read_metrics(tmp_path / "atari", 2)
    assert any(r["kind"] == "train" for _, r in rows)
    assert sum(r["kind"] == "eval" for _, r in rows) == 2


@pytest.mark.parametrize("flag", [pytest.param(False, marks=pytest.mark.slow), True])
def test_episodic_life_flag_reaches_the_training_env(flag):
    """--episodic-life makes the env the loop trains on report a lost life as terminated
    (the TD target stops there) while the game, its return and episode_done go on."""
    from experiments.atari import config_from_args, parser
    from qrl.train.host_loop import make_env

    argv = ["--variant", "classical-small", "--frames", "4000"] + ["--episodic-life"] * flag
    config = config_from_args(parser().parse_args(argv))
    assert config.env.episodic_life is flag
    assert RunConfig.from_dict(json.loads(json.dumps(config.to_dict()))).env.episodic_life is flag
    env = make_env(config, 1, seed=5)
    try:
        env.reset()
        rng = np.random.default_rng(2)
        for _ in range(2_000):
            ts = env.step(rng.integers(0, env.n_actions, 1))
            if ts.terminated[0] or ts.info["episode_done"][0]:
                break
        assert ts.terminated[0]
        assert bool(ts.info["episode_done"][0]) is not flag  # the first life lost, not the game
    finally:
        env.close()


@pytest.mark.slow  # out of make test (CI time); env round trip, CartPole resume stay
def test_atari_python_env_resume_continues_the_games_exactly(tmp_path):
    """With --atari-env python the emulators are checkpointed: interrupted + resumed equals
    uninterrupted, episode by episode, evaluation included."""
    from experiments.atari import config_from_args, parser

    args = parser().parse_args(["--variant", "classical-small", "--game", "breakout",
                                "--seeds", "2", "--frames", "2400", "--atari-env", "python",
                                "--eval-episodes", "1", "--eval-max-steps", "50",
                                "--no-tensorboard"])
    config = config_from_args(args)
    assert config.env.atari_env == "python"
    full = run(config, tmp_path / "full")
    with pytest.raises(Interrupted):
        run(config, tmp_path / "part", stop_after_steps=250)
    part = run(config, tmp_path / "part", resume=True)
    rows = read_metrics(tmp_path / "full", 2)
    assert sum(r["kind"] == "train" for _, r in rows) >= 4  # episodes on both sides of 250
    assert rows == read_metrics(tmp_path / "part", 2)
    assert full["final_eval_return"] == part["final_eval_return"]
    assert full["mean_last100_return"] == part["mean_last100_return"]


@pytest.mark.slow  # out of make test (CI time): the jax CartPole resume stays
def test_gymnasium_cartpole_resume_continues_the_episodes_exactly(tmp_path):
    config = cartpole_config(env=EnvConfig("CartPole-v1", "gymnasium"), total_frames=500)
    full = run(config, tmp_path / "full")
    with pytest.raises(Interrupted):
        run(config, tmp_path / "part", stop_after_steps=230)
    part = run(config, tmp_path / "part", resume=True)
    rows = read_metrics(tmp_path / "full", 2)
    assert sum(r["kind"] == "train" and r["frames"] > 230 for _, r in rows) >= 2
    assert rows == read_metrics(tmp_path / "part", 2)
    assert full["final_eval_return"] == part["final_eval_return"]


def cli(*args):
    # timeouts in these tests are hang guards, not speed checks: a loaded 2-core machine ran
    # a 2,000-frame resume in over 120 s
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.mark.parametrize("module,args,needle", [
    (atari, ("--variant", "X7Q", "--frames", "100"), "unknown variant"),
    (atari, ("--seeds", "0"), "--seeds"),
    (cartpole, ("--resume", "no/such/run"), "no run folder"),
    (cartpole, ("--variant", "nature"), "CartPole takes"),
    (minatar, ("--variant", "D5"), "unknown variant"),
], ids=["atari-variant", "atari-seeds", "cartpole-resume", "cartpole-variant",
        "minatar-variant"])
def test_bad_arguments_give_one_line_and_exit_2(capsys, tmp_path, monkeypatch, module, args,
                                                needle):
    monkeypatch.chdir(tmp_path)  # where a default --out would go
    code, _, err = main_exit(capsys, module, *args)
    assert code == 2
    lines = [line for line in err if line.strip()]
    assert len(lines) == 1 and needle in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_fresh_run_refuses_an_existing_run_folder(tmp_path):
    config = cartpole_config(total_frames=100)
    config.save(tmp_path / "r")
    with pytest.raises(ValueError, match="already holds a run"):
        run(config, tmp_path / "r")


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_gymnasium_cartpole_backend(tmp_path):
    config = cartpole_config(env=EnvConfig("CartPole-v1", "gymnasium"), total_frames=400)
    results = run(config, tmp_path / "gym")
    assert results["finished"] and results["frames"] == 400
    rows = read_metrics(tmp_path / "gym", 2)
    train = [r for _, r in rows if r["kind"] == "train"]
    assert train and all(r["episode_return"] == r["episode_length"] for r in train)
    assert any(r["td_loss"] is not None for r in train)


SHARDED_RUN = """
import json, sys, pathlib, jax
sys.path.insert(0, "tests")
from test_training import cartpole_config
from qrl.train.runner import run
run(cartpole_config(total_frames=300), pathlib.Path(sys.argv[1]))
print(len(jax.devices()))
"""


@pytest.mark.slow
def test_seed_axis_sharded_over_two_devices_trains_the_same(tmp_path):
    import os

    outs = {}
    for devices in (1, 2):
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
        result = subprocess.run([sys.executable, "-c", SHARDED_RUN, str(tmp_path / str(devices))],
                                capture_output=True, text=True, env=env, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
        assert result.stdout.strip().splitlines()[-1] == str(devices)
        outs[devices] = read_metrics(tmp_path / str(devices), 2)
    one, two = outs[1], outs[2]
    assert [(k, r["kind"], r["episode_return"]) for k, r in one] == \
           [(k, r["kind"], r["episode_return"]) for k, r in two]
    for (_, a), (_, b) in zip(one, two, strict=True):
        if a.get("td_loss") is not None:
            assert np.isclose(a["td_loss"], b["td_loss"], rtol=1e-5)


# out of make test (CI time): the stop handler's save is tested in-process (test_full_disk)
@pytest.mark.slow
def test_sigint_checkpoints_and_resume_finishes(tmp_path):
    import signal
    import time

    out = tmp_path / "sig"
    cmd = [sys.executable, "-m", "experiments.cartpole", "--variant", "mlp", "--seeds", "2",
           "--steps", "400000", "--chunk", "200", "--eval-every", "100000", "--out", str(out),
           "--no-tensorboard"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    metrics = out / "metrics" / "seed0.jsonl"
    deadline = time.time() + 600
    while time.time() < deadline and not (metrics.exists() and metrics.stat().st_size > 0):
        time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 130, err[-1000:]
    assert "--resume" in err
    assert Checkpoints(out / "checkpoints").latest() is not None
    assert not (out / "results.json").exists()
    config = json.loads((out / "config.json").read_text())
    config["total_frames"] = 2_000  # finish quickly: the saved config is what a resume uses
    (out / "config.json").write_text(json.dumps(config))
    done = cli("experiments.cartpole", "--resume", str(out))  # a resume takes no other flag
    assert done.returncode == 0, done.stderr[-1000:]
    assert "config.json was edited since the last start: total_frames 400000 -> 2000" \
        in done.stderr  # the hand edit is said and recorded
    assert json.loads((out / "results.json").read_text())["finished"]


def test_save_timer_is_due_after_its_minutes():
    from qrl.train.control import SaveTimer

    now = [0.0]
    timer = SaveTimer(2.0, clock=lambda: now[0])
    now[0] = 119.0
    assert not timer.due()
    now[0] = 120.0
    assert timer.due()
    timer.saved()
    assert not timer.due()
    assert not SaveTimer(0.0, clock=lambda: 1e9).due()


@pytest.mark.parametrize("minutes,saved", [
    pytest.param(0.0, [600], marks=pytest.mark.slow),
    (1e-9, [100, 200, 300, 400, 500, 600])])
def test_wall_time_checkpoints(tmp_path, monkeypatch, minutes, saved):
    """checkpoint_minutes saves between the step-count checkpoints (here: after every
    chunk), so a run killed without a signal loses at most that much wall time."""
    from qrl.train.bookkeeping import RunBook

    steps = []
    save = RunBook.save
    monkeypatch.setattr(RunBook, "save", lambda self, step, *a: (steps.append(step),
                                                                save(self, step, *a)))
    run(cartpole_config(checkpoint_every_chunks=100, checkpoint_minutes=minutes), tmp_path)
    assert steps == saved


def test_metrics_reach_the_file_while_the_run_goes_on(tmp_path):
    """Records are flushed every `flush_s` seconds, not only at checkpoints, so a running
    run can be plotted; with a long interval they wait in the buffer."""
    from qrl.train.logger import RunLogger

    for flush_s, visible in ((0.0, 1), (1e9, 0)):
        (tmp_path / str(flush_s)).mkdir()  # the run folder exists (the runner makes it)
        logger = RunLogger(tmp_path / str(flush_s), 1, tensorboard=False, flush_s=flush_s)
        logger.log(0, {"kind": "train", "frames": 10, "episode_return": 1.0})
        path = tmp_path / str(flush_s) / "metrics" / "seed0.jsonl"
        assert len(path.read_text().splitlines()) == visible
        logger.close()
        assert len(path.read_text().splitlines()) == 1

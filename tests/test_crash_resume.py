"""No lost or repeated records, verified checkpoints and an honest NaN stop.

Planted bugs each test caught (one at a time, then restored):
- `RunLogger` appending when no offsets are given (no truncation to 0):
  test_restarts_without_a_checkpoint_start_the_records_afresh;
- `once_per_step` passing every episode's `updates` through:
  test_updates_are_counted_once_and_fps_is_set_from_the_first_record;
- `book.advance` after the episodes are logged (fps 0.0 in the first chunk): same test
  (asserted, not planted);
- `Checkpoints.verify` returning at once: test_damaged_checkpoints_name_the_step_and_the_fallback;
- `drive` ignoring `from_step`: same test (asserted, not planted);
- `KeepGood.why_not` returning None: test_the_nan_stop_keeps_no_ruined_checkpoint;
- `kept_message` always claiming a checkpoint: test_a_nan_stop_before_any_checkpoint_says_so;
- the kill loop itself: the slow crash test fails if a resume repeats or loses a record
  (passed once here; no bug planted into it).
"""

import dataclasses
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from qrl.agents.config import DDQNConfig
from qrl.agents.schedules import updates_due
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig
from qrl.train.checkpoint import MANIFEST, Checkpoints
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.control import Diverged
from qrl.train.divergence import Health, KeepGood
from qrl.train.runner import run

ROOT = Path(__file__).resolve().parents[1]
AGENT = DDQNConfig(buffer_size=2_000, train_freq=1, learning_starts=100, target_period=50,
                   epsilon_schedule="linear", epsilon_duration=500, frame_skip=1,
                   lr_schedule="constant")


def config(**kw):
    base = dict(env=EnvConfig("CartPole-v1", "jax", num_envs=4),
                model=ModelConfig(variant="mlp"), agent=AGENT, seeds=2, total_frames=800,
                chunk_steps=25, eval_every_frames=400, eval_episodes=2, eval_max_steps=30,
                checkpoint_every_chunks=1, tensorboard=False)
    return RunConfig(**(base | kw))


def records(out, seeds=2):
    """Each seed's records, `fps` (wall-clock) left out."""
    rows = {}
    for k in range(seeds):
        lines = (Path(out) / "metrics" / f"seed{k}.jsonl").read_text().splitlines()
        rows[k] = [{key: v for key, v in json.loads(line).items() if key != "fps"}
                   for line in lines]
    return rows


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    cfg = config()
    return cfg, out, run(cfg, out)


def test_updates_are_counted_once_and_fps_is_set_from_the_first_record(full_run):
    cfg, out, _ = full_run
    E, fps = cfg.env.num_envs, cfg.env.num_envs * cfg.agent.frame_skip
    shared = 0
    for k in range(cfg.seeds):
        lines = [json.loads(x) for x in (out / "metrics" / f"seed{k}.jsonl").read_text()
                 .splitlines()]
        train = [r for r in lines if r["kind"] == "train"]
        assert train[0]["fps"] > 0  # frames per second at the chunk's progress update
        steps = [r["frames"] // fps for r in train]
        shared += len(steps) - len(set(steps))
        last = steps[-1]  # all updates up to the last episode's step are in the records
        owed = sum(updates_due(t, E, cfg.agent.train_freq, cfg.agent.learning_starts)
                   for t in range(1, last + 1))
        assert sum(r["updates"] for r in train) == owed > 0
    assert shared > 0  # some episodes ended together: the case counted twice before


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_restarts_without_a_checkpoint_start_the_records_afresh(full_run, tmp_path):
    """kill -9 before the first checkpoint, then --resume: the records start again (not
    appended after the old ones); a fresh run into a folder holding old metrics but no
    config.json is refused, its records left as they were."""
    cfg, out, _ = full_run
    cut = tmp_path / "cut"
    (cut / "metrics").mkdir(parents=True)
    shutil.copy(out / "config.json", cut / "config.json")
    for k in range(cfg.seeds):
        shutil.copy(out / "metrics" / f"seed{k}.jsonl", cut / "metrics" / f"seed{k}.jsonl")
        with open(cut / "metrics" / f"seed{k}.jsonl", "a") as f:
            f.write('{"kind": "train", "frames": 8, "epis')  # cut mid-line by the kill
    run(cfg, cut, resume=True)
    assert records(cut) == records(out)
    stale = tmp_path / "stale"
    shutil.copytree(out / "metrics", stale / "metrics")
    with pytest.raises(ConfigError, match="holds metrics of an earlier run but no config.json"):
        run(cfg, stale)  # refused rather than mixed with the old records
    assert records(stale) == records(out) and not (stale / "config.json").exists()


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    for i in (len(data) // 3, 2 * len(data) // 3):
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))


def test_damaged_checkpoints_name_the_step_and_the_fallback(full_run, tmp_path):
    cfg, out, _ = full_run
    part = tmp_path / "part"
    shutil.copytree(out, part)
    (part / "results.json").unlink()
    ckpt = Checkpoints(part / "checkpoints")
    older, newest = ckpt.steps()[-2:]
    step_dir = part / "checkpoints" / str(newest)
    biggest = max((p for p in step_dir.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    saved = biggest.read_bytes()
    _flip(biggest)
    with pytest.raises(ConfigError, match=f"checkpoint {newest} .*does not match its checksum"
                       f".*--from-step {older}"):
        run(cfg, part, resume=True)
    biggest.write_bytes(saved[: len(saved) // 2])
    with pytest.raises(ConfigError, match=f"checkpoint {newest} .*--from-step {older}"):
        ckpt.verify(newest)
    biggest.write_bytes(saved)
    ckpt.verify(newest)
    (step_dir / MANIFEST).unlink()
    with pytest.raises(ConfigError, match="the save did not finish.*--from-step"):
        ckpt.verify(newest)
    _flip(biggest)
    with pytest.raises(ConfigError, match="no such checkpoint"):
        run(cfg, part, resume=True, from_step=older + 1)
    # the fallback the message names: the run goes on from there, to the same records
    run(cfg, part, resume=True, from_step=older)
    assert records(part) == records(out)
    assert newest in Checkpoints(part / "checkpoints").steps()  # saved again, sound
    Checkpoints(part / "checkpoints").verify(newest)


def test_keep_good_judges_by_hand_numbers():
    guard = KeepGood()
    guard.norm0 = 2.0
    assert guard.why_not(Health(3.0, 0.5)) is None
    guard.keep(Health(3.0, 0.5))
    assert guard.min_loss == 0.5
    assert guard.why_not(Health(19_999.0, 0.5)) is None
    assert "parameter norm" in guard.why_not(Health(20_001.0, 0.5))
    assert guard.why_not(Health(3.0, 0.5e6)) is None
    assert "TD loss" in guard.why_not(Health(3.0, 0.6e6))
    assert "not finite" in guard.why_not(Health(math.inf, 0.5))
    assert "not finite" in guard.why_not(Health(3.0, math.nan))
    resumed = KeepGood(guard.keep(Health(4.0, 0.25)))
    assert (resumed.norm0, resumed.min_loss) == (2.0, 0.25)


def _param_norm(state):
    leaves = jax.tree.leaves(state.agent.train.params)
    return max(float(np.sqrt(sum(np.sum(np.square(np.asarray(x[k], np.float64)))
                                 for x in leaves))) for k in range(2))


def _like(cfg):
    from qrl.train.jax_loop import JaxStepper

    return jax.eval_shape(lambda: JaxStepper(cfg).state)


def test_the_nan_stop_keeps_no_ruined_checkpoint(tmp_path, capsys):
    """A huge learning rate (1e4): step 50's one update takes the parameters to ~1e4 each
    (finite: no NaN stop yet) just before its checkpoint; no such checkpoint is kept (the
    one before the updates stays the newest), the skip is said once, and a NaN stop, if
    it comes, names the checkpoint it kept and why the later ones were not."""
    agent = dataclasses.replace(AGENT, learning_rate=1e4, learning_starts=200, train_freq=4)
    cfg = config(agent=agent, total_frames=1200, eval_every_frames=0)
    try:
        run(cfg, tmp_path / "r")
    except Diverged as err:
        assert "the checkpoint at frame 100 (step 25) is kept (finite parameters" in str(err)
        assert "step 50 was not saved: its parameter norm" in str(err)
    assert capsys.readouterr().err.count("step 50 was not saved") == 1
    ckpt = Checkpoints(tmp_path / "r" / "checkpoints")
    assert ckpt.latest() == 25  # 100 transitions: before learning_starts
    state, _ = ckpt.restore(_like(cfg), 25)
    assert _param_norm(state) < 1e3


@pytest.mark.slow  # an end-to-end run: make test-slow (CI time)
def test_a_nan_stop_before_any_checkpoint_says_so(tmp_path):
    agent = dataclasses.replace(AGENT, learning_rate=1e30, learning_starts=20)
    cfg = config(agent=agent, checkpoint_every_chunks=1000, eval_every_frames=0)
    with pytest.raises(Diverged, match="no checkpoint was kept"):
        run(cfg, tmp_path / "r")
    assert Checkpoints(tmp_path / "r" / "checkpoints").latest() is None


def test_a_damaged_emulator_state_is_a_value_error():
    """What the host loop turns into its warning and a restart of the games."""
    pytest.importorskip("ale_py")
    from qrl.envs.atari_python import AtariPyEnv
    from qrl.envs.common import bytes_to_text, text_to_bytes

    env = AtariPyEnv("breakout", 2, seed=0)
    env.reset()
    env.step(np.zeros(2, int))
    state = env.get_state()
    data = bytearray(text_to_bytes(state["ale"][0]))
    state["ale"][0] = bytes_to_text(bytes(data[:20]))
    with pytest.raises(ValueError, match="emulator state is damaged"):
        env.set_state(state)
    env.close()


CHILD = """
import sys
from pathlib import Path
sys.path.insert(0, {root!r})
from tests.test_crash_resume import config
from qrl.train.runner import run
out = Path(sys.argv[1])
step = int(sys.argv[2]) if len(sys.argv) > 2 else None
run(config(total_frames=3000), out, resume=(out / "config.json").exists(), from_step=step)
"""


def _child(out, *args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT)), str(out),
                             *map(str, args)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_kill_9_at_random_moments_resumes_to_the_same_records(tmp_path):
    """A crash test: runs are killed (SIGKILL) at random moments (mid-chunk, mid-save,
    before the first checkpoint), resumed each time, and the records end byte for byte
    (but `fps`) the uninterrupted run's; a step whose save the kill cut short is refused
    with its fallback, which the test then takes."""
    ref = tmp_path / "ref"
    assert _child(ref).wait(timeout=600) == 0
    rng = random.Random(0)
    for trial in range(2):
        out = tmp_path / f"crash{trial}"
        kills = 0
        while True:
            proc = _child(out)
            if kills < 3:
                while not (out / "metrics").exists() and proc.poll() is None:
                    time.sleep(0.05)
                time.sleep(rng.uniform(0.0, 4.0))
                if proc.poll() is None:
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
                    kills += 1
                    continue
            _, err = proc.communicate(timeout=600)
            if proc.returncode == 2 and "--from-step" in err:
                step = int(err.split("--from-step ")[1].split()[0])
                assert _child(out, step).wait(timeout=600) == 0
            else:
                assert proc.returncode == 0, err[-2000:]
            break
        assert records(out) == records(ref)
        assert json.loads((out / "results.json").read_text())["final_eval_return"] == \
            json.loads((ref / "results.json").read_text())["final_eval_return"]


def test_a_damaged_checkpoint_is_refused_before_the_run_says_anything(full_run, tmp_path,
                                                                       capsys):
    """The CLI's resume verifies the checkpoint before it prints the config: the refusal is
    the only line (planted: verify after the announcement -> the config line comes first)."""
    from experiments._cli import start_run

    cfg, out, _ = full_run
    part = tmp_path / "part"
    shutil.copytree(out, part)
    (part / "results.json").unlink()
    newest = Checkpoints(part / "checkpoints").steps()[-1]
    step_dir = part / "checkpoints" / str(newest)
    _flip(max((p for p in step_dir.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size))
    capsys.readouterr()
    with pytest.raises(ConfigError, match=f"checkpoint {newest} "):
        start_run(cfg, part, resume=True)
    assert capsys.readouterr().err == ""


def test_a_resume_of_a_finished_run_says_so_and_changes_nothing(full_run, tmp_path, capsys):
    """It redid the final evaluation and changed results.json's wall time (issue 43).
    Planted: the `finished_results` check in `runner.run` left out (files changed)."""
    cfg, out, results = full_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    before = {p.relative_to(copy): p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    capsys.readouterr()
    again = run(cfg, copy, resume=True)
    after = {p.relative_to(copy): p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    assert after == before
    assert again == json.loads((copy / "results.json").read_text())
    assert "is a finished run" in capsys.readouterr().err


def test_a_stop_names_its_checkpoint_by_frame_and_step(tmp_path):
    """PPO's 4 envs: its checkpoint 18000 (vector steps, the folder's name) holds frame
    72,000 per seed, the unit of the progress bar and of the interrupt's "at frame": the
    stop message says both, not a bare step beside a frame count."""
    from types import SimpleNamespace

    from qrl.train.driver import last_good

    cfg = SimpleNamespace(env=SimpleNamespace(num_envs=4), frame_skip=1)
    book = SimpleNamespace(config=cfg, checkpoints=SimpleNamespace(latest=lambda: 18000))
    msg = last_good(book, tmp_path / "r")
    assert msg.startswith("the checkpoint at frame 72000 (step 18000), with its checksums, "
                          "is the last good one: continue with --resume ")
    none = SimpleNamespace(config=cfg, checkpoints=SimpleNamespace(latest=lambda: None))
    assert last_good(none, tmp_path / "r").startswith("no checkpoint was saved yet")

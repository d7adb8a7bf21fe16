"""One process per run folder (an flock on run.lock, taken before anything is written), and
what a --resume may change: no flags (refused, one line), hand edits of config.json applied
and recorded, or refused where the checkpoint depends on them.

Bugs planted and caught here (one at a time): the lock taken without LOCK_NB (the second
attempt waits forever: the run hangs, killed by `timeout`), the lock file opened following
links, the resume flags not checked, hand edits never detected, the frozen-field list
emptied (an edit of `seeds` or `buffer_size` applied on resume).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import cartpole
from experiments._cli import guarded
from qrl.errors import ConfigError
from qrl.train import config_record
from qrl.train.config import RunConfig
from qrl.train.lock import LOCK_NAME, RunLock
from qrl.train.runner import run, start

ROOT = Path(__file__).resolve().parents[1]
HOLD = ("import sys, time\nfrom qrl.train.lock import RunLock\nRunLock(sys.argv[1]).acquire()\n"
        "print('locked', flush=True)\ntime.sleep(60)\n")


def mlp_config() -> RunConfig:
    return cartpole.config_from_args(cartpole.parser().parse_args(
        ["--variant", "mlp", "--steps", "100", "--seeds", "1"]))


def test_a_second_lock_on_one_folder_is_refused(tmp_path):
    first = RunLock(tmp_path).acquire()
    with pytest.raises(ConfigError, match="another process is running in"):
        RunLock(tmp_path).acquire()
    first.release()
    RunLock(tmp_path).acquire().release()  # free again once released


def test_a_linked_lock_file_is_refused(tmp_path):
    target = tmp_path / "elsewhere"
    target.write_text("untouched")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / LOCK_NAME).symlink_to(target)
    with pytest.raises(ConfigError, match="symbolic link"):
        RunLock(run_dir).acquire()
    assert target.read_text() == "untouched"


def hold_lock(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_process_gets_one_line_and_exit_2(tmp_path, capsys):
    """Two processes on one run folder: the second, a --resume, is refused at once and the
    first one's files are left as they were."""
    run_dir = tmp_path / "run"
    config = mlp_config()
    config.save(run_dir)
    holder = hold_lock(run_dir)
    before = {p: (run_dir / p).read_bytes() for p in os.listdir(run_dir)}
    try:
        with pytest.raises(SystemExit) as exit_:
            guarded(lambda: cartpole.main(["--resume", str(run_dir)]))
        err = capsys.readouterr().err.splitlines()
        assert exit_.value.code == 2 and len(err) == 1, err
        assert "another process is running in" in err[0]
    finally:
        holder.kill()
        holder.wait()
    assert {p: (run_dir / p).read_bytes() for p in os.listdir(run_dir)} == before


def test_a_fresh_start_in_a_locked_folder_is_refused_and_removes_nothing(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    holder = hold_lock(folder)
    try:
        with pytest.raises(ConfigError, match="another process"):
            run(mlp_config(), folder, checked=True)
    finally:
        holder.kill()
        holder.wait()
    assert sorted(os.listdir(folder)) == [LOCK_NAME]


def test_resume_refuses_flags_that_would_change_the_run(tmp_path, capsys):
    mlp_config().save(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        guarded(lambda: cartpole.main(["--resume", str(tmp_path), "--steps", "50000",
                                       "--lr", "5", "--seeds=4"]))
    err = capsys.readouterr().err.splitlines()
    assert exit_.value.code == 2 and len(err) == 1, err
    assert "--steps, --lr, --seeds would change it and are refused" in err[0]
    assert "--resume" in cartpole.parser().format_help().split("refused")[0]


def started(tmp_path: Path) -> tuple[Path, RunConfig]:
    config = mlp_config()
    config.save(tmp_path)
    config_record.append(tmp_path, config, "start")
    return tmp_path, config


def edit(folder: Path, part: str | None, key: str, value) -> RunConfig:
    data = json.loads((folder / "config.json").read_text())
    (data[part] if part else data)[key] = value
    (folder / "config.json").write_text(json.dumps(data, indent=1))
    return RunConfig.load(folder)


def test_hand_edit_between_stop_and_resume_is_said_and_recorded(tmp_path, capsys):
    folder, _ = started(tmp_path)
    edited = edit(folder, "agent", "learning_rate", 1e-4)
    start(edited, folder, resume=True, resolved=None)
    err = capsys.readouterr().err.splitlines()
    assert err == ["config.json was edited since the last start: agent.learning_rate 0.001 -> "
                   "0.0001; applying it (recorded in config_history.jsonl)"]
    history = [json.loads(line) for line in (folder / config_record.HISTORY).read_text()
               .splitlines()]
    assert [h["event"] for h in history] == ["start", "resume"]
    assert history[1]["edited"] == {"agent.learning_rate": [0.001, 0.0001]}
    start(edited, folder, resume=True, resolved=None)  # no new edit: nothing said
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(("part", "key", "value"), [(None, "seeds", 3),
                                                     ("agent", "buffer_size", 10)])
def test_hand_edit_of_a_field_the_checkpoint_depends_on_is_refused(tmp_path, part, key,
                                                                   value):
    folder, _ = started(tmp_path)
    edited = edit(folder, part, key, value)
    with pytest.raises(ConfigError, match="undo the edit or start a new run"):
        start(edited, folder, resume=True, resolved=None)

"""Bad input to a training CLI is one stderr line and exit 2, before any work and before
anything is written; a full disk or an unwritable path is one line too; --help answers
without running anything and shows defaults.

Bugs planted and caught here (one at a time): the CLI skipping the preflight (the model
built only inside the loop: a traceback); preflight not turning the builders' ValueError
into a ConfigError (a traceback, exit 1); the config printed before the refusals (two
lines); `--eval-every` typed `int` (-1 accepted); the seeds bound removed; the disk-error
handler not following `__cause__`; the failed-start clean-up removing a folder that already
held a checkpoint; the disk-error handler placed before the stop handler (SIGINT exit 1).
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import atari, cartpole, minatar
from experiments._cli import guarded

from conftest import main_exit

ROOT = Path(__file__).resolve().parents[1]


BAD = [
    (atari, ["--variant", "D5Q", "--game", "alien", "--dry-run"], "18 actions"),
    (atari, ["--variant", "D3Q", "--dry-run"], "qubits must be in 4..16"),
    (atari, ["--qubits", "3", "--dry-run"], "qubits must be in 4..16"),
    (atari, ["--variant", "mlp", "--frames", "2000", "--seeds", "1"], "flat observation"),
    (atari, ["--variant", "D5Q", "--game", "alien", "--frames", "2000", "--seeds", "1"],
     "18 actions"),
    (atari, ["--checkpoint-minutes", "nan"], "finite number >= 0"),
    (atari, ["--sticky", "1.5"], "probability"),
    (cartpole, ["--variant", "D3D"], "qubits must be in 4..16"),
    (cartpole, ["--variant", "nature"], "hybrid variants, 'mlp' or 'mlp-small'"),
    (cartpole, ["--eval-every", "-1"], "integer >= 0"),
    (cartpole, ["--seed", "-1"], "integer >= 0"),
    (cartpole, ["--seed", str(2**31)], "31-bit PRNG"),
    (cartpole, ["--seeds", "1000000000"], "<= 1,024"),
    (cartpole, ["--chunk", "1000000000"], "<= 100,000"),
    (cartpole, ["--lr", "0"], "finite number > 0"),
    (cartpole, ["--lr", "-1"], "finite number > 0"),
    (cartpole, ["--lr", "nan"], "finite number > 0"),
    (cartpole, ["--lr-end", "inf"], "finite number > 0"),
    (minatar, ["--buffer-size", "1000000000", "--steps", "200"], "GiB is free"),
    (minatar, ["--variant", "C3Q"], "qubits must be in 4..16"),
    # issue 43: sizes that cannot fit, and int32 overflows deep in JAX
    (cartpole, ["--variant", "D4D", "--arch", "reupload", "--layers", "1000000"],
     "<= 1,000 (deeper circuits do not fit in memory"),
    (cartpole, ["--target-period", "1000000000000"], "<= 2,147,483,647"),
    (cartpole, ["--train-freq", "1000000000000"], "<= 2,147,483,647"),
    (cartpole, ["--variant", "D4D", "--shots", "1000000000000000"], "<= 2,147,483,647"),
]


@pytest.mark.parametrize(("module", "argv", "says"), BAD,
                         ids=[f"{m.__name__.split('.')[-1]}{' '.join(a)}" for m, a, _ in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(capsys, tmp_path, module, argv, says):
    out = tmp_path / "run"
    dry = "--dry-run" in argv
    code, _, err = main_exit(capsys, module, *argv, *([] if dry else ["--out", out]))
    assert code == 2
    assert len(err) == 1 and err[0].startswith("error: ") and says in err[0], err
    assert not out.exists()


@pytest.mark.parametrize(("name", "says"), [
    ("", "an empty path"), ("x" * 300, "is 300 bytes; a file name holds at most 255"),
    ("/".join(["y" * 250] * 20), "a path holds at most 4095"),
    ("bad\udcff\udcfe", "not valid UTF-8")], ids=["empty", "long-name", "long-path", "utf8"])
def test_bad_out_paths_are_one_line_and_make_nothing(capsys, tmp_path, monkeypatch, name, says):
    """Each gave a traceback (the non-UTF-8 one after a half-made folder); '' wrote the run
    into the current folder. Planted: Parser.add_argument not swapping in path_arg."""
    monkeypatch.chdir(tmp_path)
    code, _, err = main_exit(capsys, cartpole, "--variant", "mlp", "--steps", "100", "--out", name)
    assert code == 2 and len(err) == 1 and says in err[0], err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", [".", "/", "runs/"])
def test_paths_without_a_last_name_are_paths(name):
    """'.' and '/' have no name parts: path_arg refused them (max() of nothing), so
    `figures .` said "invalid path_arg value"."""
    from experiments._cli import path_arg

    assert path_arg(name) == Path(name)


def test_out_naming_a_file_or_a_path_under_a_file(capsys, tmp_path):
    file = tmp_path / "afile"
    file.write_text("keep")
    for out, says in ((file, "is a file"), (file / "run", "cannot create the run folder")):
        code, _, err = main_exit(capsys, cartpole, "--variant", "mlp", "--steps", "100",
                                 "--out", out)
        assert code == 2 and len(err) == 1 and says in err[0], err
    assert file.read_text() == "keep"


@pytest.mark.parametrize("left", ["metrics", "checkpoints", "results.json"])
def test_a_fresh_run_refuses_an_earlier_runs_files(capsys, tmp_path, left):
    """Old metrics without a config.json: a new run there would append to them."""
    out = tmp_path / "run"
    (out / left).mkdir(parents=True)
    code, _, err = main_exit(capsys, cartpole, "--variant", "mlp", "--steps", "100", "--out", out)
    assert code == 2 and len(err) == 1 and f"holds {left} of an earlier run" in err[0], err
    assert os.listdir(out) == [left]


def test_unwritable_out_folder_is_one_line(capsys, tmp_path, monkeypatch):
    """An EACCES from creating the folder (simulated: the tests may run as root)."""
    def refuse(self, *a, **k):
        raise PermissionError(errno.EACCES, "Permission denied", str(self))

    monkeypatch.setattr(Path, "mkdir", refuse)
    code, _, err = main_exit(capsys, cartpole, "--variant", "mlp", "--steps", "100",
                             "--out", tmp_path / "ro" / "run")
    assert code == 2 and len(err) == 1 and "Permission denied" in err[0], err
    assert "writable --out" in err[0]


def test_a_start_that_fails_after_the_folder_exists_removes_what_it_made(capsys, tmp_path,
                                                                         monkeypatch):
    """The loop fails (an internal error keeps its traceback), before any checkpoint: the
    folder this process created is gone; in a folder that existed, only its own files go."""
    def boom(config, out, resume, **kwargs):
        saved = json.loads((out / "config.json").read_text())  # saved just before the loop
        assert {"backend", "device", "jax", "qrl", "commit"} <= set(saved["resolved"])
        (out / "metrics").mkdir()
        raise RuntimeError("internal")

    monkeypatch.setattr("qrl.train.jax_loop.train_jax", boom)
    fresh = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError, match="internal"):
        cartpole.main(["--variant", "mlp", "--steps", "100", "--out", str(fresh)])
    assert not (tmp_path / "a").exists()
    old = tmp_path / "old"
    old.mkdir()
    (old / "notes.txt").write_text("mine")
    with pytest.raises(RuntimeError):
        cartpole.main(["--variant", "mlp", "--steps", "100", "--out", str(old)])
    assert sorted(os.listdir(old)) == ["notes.txt"]


def test_full_disk_is_one_line_naming_the_path_and_keeps_checkpoints(capsys, tmp_path,
                                                                     monkeypatch):
    """ENOSPC deep in a run (wrapped by a library, as orbax does) after a checkpoint."""
    out = tmp_path / "run"

    def full(config, out, resume, **kwargs):
        (out / "checkpoints" / "10").mkdir(parents=True)
        (out / "checkpoints" / "10" / "state").write_text("saved")
        try:
            raise OSError(errno.ENOSPC, "No space left on device", str(out / "metrics"))
        except OSError as err:
            raise RuntimeError("write failed") from err

    monkeypatch.setattr("qrl.train.jax_loop.train_jax", full)
    code, _, err = main_exit(capsys, cartpole, "--variant", "mlp", "--steps", "100", "--out", out)
    assert code == 2
    assert len([e for e in err if e.startswith("error:")]) == 1
    assert str(out / "metrics") in err[-1] and "disk is full" in err[-1]
    assert (out / "checkpoints" / "10" / "state").read_text() == "saved"
    assert (out / "config.json").is_file()


@pytest.mark.parametrize("number", [errno.EROFS, errno.EACCES])
def test_unwritable_file_mid_run_is_one_line(capsys, number):
    def main():
        raise OSError(number, os.strerror(number), "/some/run/results.json")

    with pytest.raises(SystemExit) as exit_:
        guarded(main)
    err = capsys.readouterr().err.splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and "/some/run/results.json" in err[0]


def test_other_errors_keep_their_traceback():
    with pytest.raises(OSError):
        guarded(lambda: (_ for _ in ()).throw(OSError(errno.EIO, "I/O error", "x")))


def test_real_entry_point_one_line_exit_2():
    """`python -m experiments.atari --variant D5Q --game alien --dry-run` as a user types it."""
    pytest.importorskip("ale_py")
    proc = subprocess.run([sys.executable, "-m", "experiments.atari", "--variant", "D5Q",
                           "--game", "alien", "--dry-run"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2
    assert len(proc.stderr.splitlines()) == 1 and "18 actions" in proc.stderr


def test_a_stop_and_a_divergence_keep_their_exit_status(capsys):
    """The disk-error handler must not swallow the stops (130) and divergences (1)."""
    from qrl.train.control import Diverged, Interrupted

    for err, code in ((Interrupted("stopped by signal 2"), 130), (Diverged("NaN"), 1)):
        def main(err=err):
            raise err

        with pytest.raises(SystemExit) as exit_:
            guarded(main)
        assert exit_.value.code == code


def test_a_reader_that_leaves_early_gets_no_traceback():
    """`python -m experiments.study list | head -1`: the pipe closes before the tool has
    written; it stops quietly (exit 141, as shell tools do), no traceback, no 'Exception
    ignored' at exit."""
    proc = subprocess.Popen([sys.executable, "-m", "experiments.study", "list", "--study",
                             "answers-that-hold"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=Path(__file__).resolve().parents[1])
    proc.stdout.close()  # the reader is gone before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == "", err

"""Start or resume a run: check and build everything first, lock the folder, save the config,
then pick the loop for the env backend.  A start that fails before its first checkpoint
leaves nothing behind that it created."""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from qrl.errors import ConfigError
from qrl.models.qnetwork import resolve_model
from qrl.train import config_record
from qrl.train.config import RunConfig
from qrl.train.control import Diverged, Interrupted
from qrl.train.disk import disk_error
from qrl.train.lock import RunLock
from qrl.train.preflight import preflight


def prepare_out(config: RunConfig, out: Path, resume: bool,
                resolved: dict[str, Any] | None = None) -> None:
    """A fresh run refuses a folder that already holds a run; a resume needs one."""
    out = Path(out)
    if resume:
        if not (out / "config.json").is_file():
            raise ConfigError(f"--resume {out}: no run there (missing config.json)")
        return
    if (out / "config.json").exists() or (out / "config.json").is_symlink():
        raise ConfigError(f"{out} already holds a run; continue it with --resume {out}, "
                          "or choose another --out")
    config.save(out, resolved)


RUN_FILES = ("metrics", "checkpoints", "results.json")
"""What a run writes besides config.json: a fresh start refuses a folder holding any."""


def check_out(out: Path, resume: bool) -> None:
    """The cheap refusals of a run folder, before anything is built: a file in the way, a
    fresh run into a folder that holds one, a resume of a folder that holds none."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder; choose another --out")
    config = out / "config.json"
    if resume and not config.is_file():
        raise ConfigError(f"--resume {out}: no run there (missing config.json)")
    if not resume and (config.exists() or config.is_symlink()):
        raise ConfigError(f"{out} already holds a run; continue it with --resume {out}, "
                          "or choose another --out")
    left = [name for name in RUN_FILES if (out / name).exists() or (out / name).is_symlink()]
    if not resume and left:
        raise ConfigError(f"{out} holds {', '.join(left)} of an earlier run but no config.json;"
                          " a new run there would mix records: choose another --out or remove "
                          "them")


def make_folder(out: Path) -> Path | None:
    """Create `out` (and missing parents); the topmost folder created, None if it existed.
    A file in the way or an unwritable parent is one ConfigError line."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder; choose another --out")
    top = None
    for folder in (*reversed(out.parents), out):
        if not folder.exists():
            top = top or folder
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"cannot create the run folder {out} ({err.strerror}); choose a "
                          "writable --out") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(f"the run folder {out} is not writable; choose a writable --out")
    return top


def has_checkpoint(out: Path) -> bool:
    folder = out / "checkpoints"
    try:
        return folder.is_dir() and any(folder.iterdir())
    except OSError:
        return False


def remove_created(out: Path, top: Path | None, before: set[str]) -> None:
    """Undo a failed start: the folders it created, else the entries it added to `out`."""
    if top is not None:
        shutil.rmtree(top, ignore_errors=True)
        return
    for name in set(os.listdir(out)) - before:
        path = out / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


def check_checkpoint(out: Path, from_step: int | None) -> int | None:
    """On resume, the checkpoint to be restored verified against its checksums before the
    run says anything (damage is the restore's one ConfigError line, naming the fallback);
    the step verified (the driver does not hash it again), None if none was."""
    folder = out / "checkpoints"
    if folder.is_symlink() or not folder.is_dir():
        return None  # the driver refuses a link, and starts afresh without checkpoints
    from qrl.train.checkpoint import Checkpoints

    ckpt = Checkpoints(folder)
    try:
        step = ckpt.latest() if from_step is None else from_step
        if step is None or step not in ckpt.steps():
            return None
        ckpt.verify(step)
        return step
    finally:
        ckpt.close()


def finished_results(out: Path, config: RunConfig) -> dict[str, Any] | None:
    """results.json's content if `out` holds a run that finished its whole budget (by its
    config, which a hand edit may have extended), else None."""
    import json

    from qrl.train.safe_files import read_text

    try:
        results = json.loads(read_text(out, "results.json"))
    except (OSError, ValueError, RecursionError):
        return None  # absent or damaged: the run goes on (and rewrites it)
    frames = results.get("frames") if isinstance(results, dict) else None
    done = isinstance(results, dict) and results.get("finished") is True
    if done and isinstance(frames, int) and frames >= config.total_frames:
        return results
    return None


def start(config: RunConfig, out: Path, resume: bool,
          resolved: dict[str, Any] | None) -> None:
    """Save (fresh) or re-check (resume) the config and record it in the folder's history."""
    prepare_out(config, out, resume, None if resume else resolved)
    if not resume:
        config_record.append(out, config, "start", resolved=resolved)
        return
    edits = config_record.hand_edits(out, config)
    for name, (old, new) in edits.items():
        print(f"config.json was edited since the last start: {name} {old!r} -> {new!r}; "
              f"applying it (recorded in {config_record.HISTORY})", file=sys.stderr)
    config_record.append(out, config, "resume", edits, resolved)


def run(config: RunConfig, out: Path, resume: bool = False, checked: bool = False,
        announce: Callable[[], None] | None = None, **kwargs: Any) -> dict[str, Any]:
    """Train per `config` into `out` and return results.json's content (`checked`: the
    caller ran `preflight(config)` already; `announce` is called once the run has started,
    after every refusal)."""
    from qrl.train.provenance import resolved

    config = dataclasses.replace(config, model=resolve_model(config.model))
    out = Path(out)
    check_out(out, resume)
    if not checked:
        preflight(config)  # every refusal before anything is written
    top = make_folder(out)
    before = set(os.listdir(out))
    lock = RunLock(out)
    try:
        lock.acquire()
        done = finished_results(out, config) if resume and "from_step" not in kwargs else None
        if done is not None:
            print(f"{out} is a finished run (results.json): nothing was changed; to train "
                  "it further raise total_frames in its config.json, or redo its end with "
                  "--from-step N", file=sys.stderr)
            return done
        if resume:
            kwargs["verified_step"] = check_checkpoint(out, kwargs.get("from_step"))
        start(config, out, resume, resolved())
        if announce is not None:
            announce()
        if config.algo == "ppo":
            from qrl.train.ppo_loop import train_ppo

            return train_ppo(config, out, resume, **kwargs)
        if config.env.backend == "jax":
            from qrl.train.jax_loop import train_jax

            return train_jax(config, out, resume, **kwargs)
        from qrl.train.host_loop import train_host

        return train_host(config, out, resume, **kwargs)
    except (Interrupted, Diverged):
        raise
    except BaseException as err:
        locked_out = isinstance(err, ConfigError) and lock.fd is None
        undone = not resume and not has_checkpoint(out) and not locked_out
        if undone:
            lock.release()
            remove_created(out, top, before)
        found = disk_error(err)
        if found is not None:  # what the one line says to do next
            found.advice = ("then start it again (nothing was kept: it had no checkpoint yet)"
                            if undone else f"then continue with --resume {out} (the "
                            "checkpoints already written are intact)")
        raise
    finally:
        lock.release()


"""The studies (what makes a hybrid learn, answers that hold, policies): run a study's arms,
keep each finished arm's compact summary in the repository, then write its page from the
summaries.

    python -m experiments.study run --root runs/study                 # every arm, restartable
    python -m experiments.study run --root runs/study --only cartpole # or minatar, a game, an arm
    python -m experiments.study summarize --root runs/study           # summaries from run folders
    python -m experiments.study report                                # tables + figures
    python -m experiments.study run --study answers-that-hold --root runs/hold
    python -m experiments.study run --study policies --root runs/policies  # PPO against DDQN

`run` starts each arm's command (qrl/analysis/study_arms.py) with `--out ROOT/<arm>`, one
after the other; an arm whose folder holds a finished run is skipped, an interrupted one is
resumed, and one another process is running (its run.lock or its claim held) is left to it,
so two `run` processes on one root share the arms (an arm's state is read after it is
claimed). Each command's process wall time, exit status and commit go to ROOT/walls.jsonl
(also when the arm or the runner fails), its output to ROOT/logs/; each finished arm's
summary to docs/results/data/<study>/<arm>.json. The root is data: a link or special file
below it is refused, never followed. Ctrl-C (or SIGTERM) is passed on to the training arm
once, which saves its checkpoint and stops; the runner then stops (exit 130) and a later
`run` resumes it; a second Ctrl-C stops the arm at once.

`report` rewrites the study's tables between the `<!-- study:NAME -->` markers of
docs/results/<study>.md from the summaries alone (no run folder needed) and draws its
figures into docs/figures/; a table with no summary behind it is left as it is.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from experiments._cli import Parser, description, guarded, positive
from experiments.results import commit
from qrl.analysis.results_pages import machine
from qrl.analysis.study_arms import DEFAULT_STUDY, STUDIES, Arm, Study, study
from qrl.errors import ConfigError
from qrl.train import safe_files
from qrl.train.runs import FINISHED, read_json, run_status

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results"
FIGURES = REPO / "docs" / "figures"
WALLS = "walls.jsonl"
MACHINE = "machine.json"
INTERRUPTED = 130


class Signals:
    """SIGINT/SIGTERM while `run` works: remembered, and passed on once to the running
    arm's process group (the arm runs in its own session, so the terminal's Ctrl-C does not
    reach it directly and it gets each signal exactly once)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.child: subprocess.Popen | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, frame: object) -> None:
        first = self.received is None
        self.received = signum
        training = self.child is not None and self.child.poll() is None
        if training:
            try:
                os.killpg(self.child.pid, signum)
            except ProcessLookupError:
                pass
        if first:  # the one line the user sees (the arm's own output goes to ROOT/logs/)
            name = signal.Signals(signum).name
            again = "the arm stops at once" if signum == signal.SIGINT else "wait"
            now = ("the training arm saves its checkpoint and stops, then the study stops "
                   f"({name} again: {again})" if training
                   else "the study stops before its next arm")
            print(f"interrupted ({name}): {now}; run the same `run` command again to resume",
                  file=sys.stderr, flush=True)

    def __enter__(self) -> Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._previous.items():
            signal.signal(sig, old)


def _held(root: Path, rel: str) -> bool:
    """Whether another process holds an flock on `root/rel` (False if it does not exist)."""
    try:
        f = safe_files.open_in(root, rel, "rb")
    except FileNotFoundError:
        return False
    with f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
    return False


def _claim(root: Path, arm: Arm) -> IO[bytes] | None:
    """An flock on ROOT/logs/<arm>.claim (released when closed or this process ends), or
    None if another `run` holds it."""
    f = safe_files.open_in(root, f"logs/{arm.name}.claim", "a+b")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None
    return f


def _append_wall(root: Path, record: dict) -> None:
    with safe_files.open_in(root, WALLS, "ab") as f:
        f.write((json.dumps(record) + "\n").encode())


def _launch(cmd: list[str], out: IO[bytes], err: IO[bytes]) -> subprocess.Popen:
    """The arm's process, in a session of its own (Ctrl-C reaches it only through us)."""
    return subprocess.Popen(cmd, cwd=REPO, stdout=out, stderr=err, start_new_session=True)


def _wait(proc: subprocess.Popen) -> int:
    """The arm's exit status once it has ended (signals to us are passed on meanwhile)."""
    while True:
        try:
            return proc.wait()
        except InterruptedError:  # pragma: no cover - PEP 475 retries for us
            continue


def run_arm(root: Path, arm: Arm, signals: Signals, on_finish=None) -> str:
    """Run (or resume) one arm; what happened, in a word. The arm's state is read after it
    is claimed, so two runners never both start or resume it."""
    safe_files.check_dir(root, arm.name)
    claim = _claim(root, arm)
    if claim is None:
        return "claimed by another run"
    try:
        folder = root / arm.name
        if folder.is_dir() and run_status(folder) == FINISHED:
            if on_finish is not None:
                on_finish(arm)
            return "finished already"
        if folder.is_dir() and _held(root, f"{arm.name}/run.lock"):
            return "running in another process"
        resume = safe_files.is_regular(folder / "config.json")
        argv = ["--resume", str(folder)] if resume else [*arm.argv(), "--out", str(folder)]
        cmd = [sys.executable, "-m", arm.module, *argv]
        print(f"{arm.name}: {'resuming' if resume else 'starting'}: {' '.join(cmd[1:])}",
              flush=True)
        with (safe_files.open_in(root, f"logs/{arm.name}.out", "ab") as out,
              safe_files.open_in(root, f"logs/{arm.name}.err", "ab") as err):
            start = time.monotonic()
            rc: int | None = None
            try:
                signals.child = _launch(cmd, out, err)
                rc = _wait(signals.child)
            finally:
                proc, signals.child = signals.child, None
                if proc is not None and proc.poll() is None:  # we failed, not the arm
                    os.killpg(proc.pid, signal.SIGINT)
                    rc = proc.wait()
                wall = time.monotonic() - start
                _append_wall(root, {"arm": arm.name, "command": arm.command(),
                                    "resumed": resume, "rc": rc, "wall_s": round(wall, 1),
                                    "interrupted": signals.received is not None,
                                    "commit": commit()})
        if rc == 0 and on_finish is not None:
            on_finish(arm)
        return f"exit {rc} after {wall:.0f} s" + ("" if rc == 0 else
                                                  f" (see {root / 'logs' / arm.name}.err)")
    finally:
        claim.close()


def walls(root: Path) -> dict[str, float]:
    """Per arm, the summed process wall time of its successful commands in walls.jsonl."""
    total: dict[str, float] = {}
    try:
        text = safe_files.read_text(root, WALLS)
    except (OSError, ConfigError):
        return total
    for line in text.splitlines():
        try:
            rec = json.loads(line)
            if rec.get("rc") == 0:
                total[rec["arm"]] = total.get(rec["arm"], 0.0) + float(rec["wall_s"])
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
    return total


def check_root(root: Path, create: bool) -> Path:
    """`root` if it is (or, with `create`, now is) a folder; else one ConfigError line. A
    link among the study's own files below it is refused by `safe_files` when met."""
    if root.is_symlink() and not root.is_dir():
        raise ConfigError(f"--root {root} is a dangling link; give a folder")
    if root.exists() and not root.is_dir():
        raise ConfigError(f"--root {root} is not a folder; give a folder for the study's runs")
    if not root.exists():
        if not create:
            raise ConfigError(f"no study folder {root}; run `python -m experiments.study run "
                              f"--root {root}` first")
        try:
            root.mkdir(parents=True)
        except OSError as err:
            raise ConfigError(f"cannot create --root {root} ({err.strerror or err}); give a "
                              "writable folder") from None
    if not os.access(root, os.W_OK | os.X_OK) and create:
        raise ConfigError(f"--root {root} is not writable; give a writable folder")
    return root


def _start(root: Path) -> None:
    """The study folder's logs/ and machine.json (links refused, not followed)."""
    safe_files.make_dirs(root, "logs")
    try:
        safe_files.read_bytes(root, MACHINE)
    except FileNotFoundError:
        if os.path.lexists(root / MACHINE):  # a dangling link
            raise ConfigError(f"{root / MACHINE} is a link; a study folder holds only plain "
                              "files and folders (remove it)") from None
        safe_files.write_text(root, MACHINE, json.dumps({"machine": machine()}) + "\n")
    with safe_files.open_in(root, WALLS, "ab"):
        pass  # refuses a link before any arm runs


def run_study(root: Path, the_study: Study, arms: Sequence[Arm], data: Path) -> int:
    from qrl.analysis.study_summary import write_summary

    check_root(root, create=True)
    _start(root)

    def on_finish(arm: Arm) -> None:
        try:
            path = write_summary(root / arm.name, arm, data, walls(root).get(arm.name))
            print(f"{arm.name}: summary {path}", flush=True)
        except (OSError, ConfigError, ValueError) as err:
            print(f"warning: {arm.name}: no summary written ({str(err).splitlines()[0]})",
                  file=sys.stderr)

    with Signals() as signals:
        for arm in arms:
            if signals.received is not None:
                break
            print(f"{arm.name}: {run_arm(root, arm, signals, on_finish)}", flush=True)
    if signals.received is not None:  # said in one line when it came (Signals)
        return INTERRUPTED
    return 0


def summarize(root: Path, arms: Sequence[Arm], data: Path) -> int:
    """Write the summary of every finished arm's run folder; the arms left out are named."""
    from qrl.analysis.study_summary import write_summary

    check_root(root, create=False)
    totals = walls(root)
    for arm in arms:
        folder = root / arm.name
        safe_files.check_dir(root, arm.name)
        if not folder.is_dir() or run_status(folder) != FINISHED:
            print(f"{arm.name}: not finished, no summary")
            continue
        print(f"wrote {write_summary(folder, arm, data, totals.get(arm.name))}")
    return 0


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.study", description=description(__doc__))
    p.add_argument("action", choices=("run", "summarize", "report", "list"),
                   help="run the arms, write their summaries from finished run folders, "
                        "write the page from the summaries, or list the arms")
    p.add_argument("--study", default=DEFAULT_STUDY, choices=tuple(STUDIES),
                   help="which study: its arms, page and data folder")
    p.add_argument("--root", help="folder holding one run per arm (default: runs/study, "
                                  "or runs/<study> for the other studies)")
    p.add_argument("--only", nargs="+", metavar="ARM",
                   help="arms: cartpole, minatar, a MinAtar game, or arm names")
    p.add_argument("--page", help="the page whose study tables to rewrite (default: "
                                  "docs/results/<study>.md)")
    p.add_argument("--data", help="folder of the study's summaries (default: "
                                  "docs/results/data/<study>)")
    p.add_argument("--figures", default=str(FIGURES), help="folder for the figures")
    p.add_argument("--delta", type=float, nargs="+", default=[0.5, 0.9],
                   help="answers-that-hold: the fractions of runs for sample complexity")
    p.add_argument("--resamples", type=positive, default=10_000,
                   help="bootstrap resamples of the report's intervals")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    the_study = study(args.study)
    try:
        arms = the_study.select(args.only)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if any(not 0 < d <= 1 for d in args.delta):
        raise ConfigError(f"--delta takes fractions in (0, 1], got {args.delta}")
    default_root = "runs/study" if the_study.name == DEFAULT_STUDY else f"runs/{args.study}"
    root = Path(args.root or default_root)
    data = Path(args.data) if args.data else RESULTS / "data" / the_study.name
    if args.action == "list":
        for arm in arms:
            print(f"{arm.name:28s} {arm.command()}")
        return 0
    if args.action == "run":
        return run_study(root, the_study, arms, data)
    if args.action == "summarize":
        return summarize(root, arms, data)
    from qrl.analysis.study_report import write_report

    page = Path(args.page) if args.page else RESULTS / f"{the_study.name}.md"
    if not page.is_file():
        raise ConfigError(f"no page {page}; give --page a Markdown file with the study's "
                          "markers")
    machine_info = None
    if args.root:
        check_root(root, create=False)
        machine_info = read_json(root / MACHINE)
    written = write_report(the_study, arms, data, page, Path(args.figures),
                           walls(root) if args.root else {}, machine_info,
                           deltas=tuple(args.delta), reps=args.resamples)
    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    guarded(main)

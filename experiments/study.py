"""What makes a hybrid learn (the paper's Future Work): run the study's arms, then write its
page with rliable aggregates.

    python -m experiments.study run --root runs/study                 # every arm, restartable
    python -m experiments.study run --root runs/study --only cartpole # or minatar, a game, an arm
    python -m experiments.study report --root runs/study              # tables + figures

`run` starts each arm's command (qrl/analysis/study_arms.py) with `--out ROOT/<arm>`, one
after the other; an arm whose folder holds a finished run is skipped, an interrupted one is
resumed, and one another process is running (its run.lock or its claim held) is left to it,
so two `run` processes on one root share the arms. Each command's process wall time, exit
status and commit go to ROOT/walls.jsonl, its output to ROOT/logs/. `report` rewrites the
study's tables between the `<!-- study:NAME -->` markers of
docs/results/what-makes-it-learn.md and draws its figures into docs/figures/.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from experiments._cli import Parser, description, guarded
from experiments.results import commit
from qrl.analysis.results_pages import machine
from qrl.analysis.study_arms import Arm, select
from qrl.errors import ConfigError
from qrl.train.runs import FINISHED, read_json, run_status

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "results" / "what-makes-it-learn.md"
FIGURES = REPO / "docs" / "figures"
WALLS = "walls.jsonl"


def _held(path: Path) -> bool:
    """Whether another process holds an flock on `path` (False if it does not exist)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _claim(root: Path, arm: Arm) -> int | None:
    """An flock on ROOT/logs/<arm>.claim (released when this process ends), or None if
    another `run` holds it."""
    fd = os.open(root / "logs" / f"{arm.name}.claim", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW,
                 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def run_arm(root: Path, arm: Arm) -> str:
    """Run (or resume) one arm; what happened, in a word."""
    folder = root / arm.name
    if folder.is_dir() and run_status(folder) == FINISHED:
        return "finished already"
    if _held(folder / "run.lock"):
        return "running in another process"
    fd = _claim(root, arm)
    if fd is None:
        return "claimed by another run"
    try:
        resume = (folder / "config.json").is_file()
        argv = ["--resume", str(folder)] if resume else [*arm.argv(), "--out", str(folder)]
        cmd = [sys.executable, "-m", arm.module, *argv]
        print(f"{arm.name}: {'resuming' if resume else 'starting'}: {' '.join(cmd[1:])}",
              flush=True)
        start = time.monotonic()
        with (open(root / "logs" / f"{arm.name}.out", "a") as out,
              open(root / "logs" / f"{arm.name}.err", "a") as err):
            rc = subprocess.run(cmd, cwd=REPO, stdout=out, stderr=err).returncode
        wall = time.monotonic() - start
        record = {"arm": arm.name, "command": arm.command(), "resumed": resume, "rc": rc,
                  "wall_s": round(wall, 1), "commit": commit()}
        with open(root / WALLS, "a") as f:
            f.write(json.dumps(record) + "\n")
        return f"exit {rc} after {wall:.0f} s" + ("" if rc == 0 else
                                                  f" (see {root / 'logs' / arm.name}.err)")
    finally:
        os.close(fd)


def walls(root: Path) -> dict[str, float]:
    """Per arm, the summed process wall time of its successful commands in walls.jsonl."""
    total: dict[str, float] = {}
    path = root / WALLS
    if not path.is_file() or path.is_symlink():
        return total
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            if rec.get("rc") == 0:
                total[rec["arm"]] = total.get(rec["arm"], 0.0) + float(rec["wall_s"])
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
    return total


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.study", description=description(__doc__))
    p.add_argument("action", choices=("run", "report", "list"),
                   help="run the arms, write the page from their folders, or list the arms")
    p.add_argument("--root", default="runs/study", help="folder holding one run per arm")
    p.add_argument("--only", nargs="+", metavar="ARM",
                   help="arms: cartpole, minatar, a MinAtar game, or arm names")
    p.add_argument("--page", default=str(PAGE), help="the page whose study tables to rewrite")
    p.add_argument("--figures", default=str(FIGURES), help="folder for the figures")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        arms = select(args.only)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    root = Path(args.root)
    if args.action == "list":
        for arm in arms:
            print(f"{arm.name:28s} {arm.command()}")
        return 0
    if args.action == "run":
        (root / "logs").mkdir(parents=True, exist_ok=True)
        if not (root / "machine.json").exists():
            (root / "machine.json").write_text(json.dumps({"machine": machine()}) + "\n")
        for arm in arms:
            print(f"{arm.name}: {run_arm(root, arm)}", flush=True)
        return 0
    from qrl.analysis.study_report import write_report

    if not root.is_dir():
        raise ConfigError(f"no study folder {root}; run `python -m experiments.study run "
                          f"--root {root}` first")
    written = write_report(root, arms, Path(args.page), Path(args.figures), walls(root),
                           read_json(root / "machine.json"))
    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    guarded(main)


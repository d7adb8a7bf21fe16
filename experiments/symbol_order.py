"""The symbol-order study (issue 17): released + tfq_sorted vs released + circuit vs paper.

    python -m experiments.symbol_order study --task cartpole     # the three arms, one by one
    python -m experiments.symbol_order train --task minatar --arm released-tfq -- --steps 3000
    python -m experiments.symbol_order report                    # figures and tables

Each arm runs the task's own experiment (`experiments.cartpole` / `experiments.minatar`) with
its default protocol; only `--arch` and the symbol order differ. Where that experiment has no
`--symbol-order` flag, the arm sets `ModelConfig.symbol_order` in the experiment's namespace
and checks the saved config.json says so. Extra arguments after `--` go to the experiment.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import subprocess
import sys
import time
from pathlib import Path

from experiments._cli import Parser, description, guarded
from qrl.analysis.symbol_order import (
    ARMS,
    TASKS,
    arm,
    arm_table,
    common_frames,
    contrast_table,
    draw_study,
    load_arms,
    run_folder,
    truncate,
)
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig
from qrl.train.runs import load_config, load_results, read_json, run_status

ROOT = Path("runs/symbol-order")
FIGURES = Path("docs/figures")


def git(*args: str) -> str:
    """Output of a git command in the working tree ('' if git fails)."""
    done = subprocess.run(["git", *args], capture_output=True, text=True, check=False)
    return done.stdout.strip() if done.returncode == 0 else ""


def tree_state() -> dict:
    """The commit and the changed source files of the (shared) working tree, right now."""
    changed = git("status", "--porcelain", "--", "qrl", "experiments").splitlines()
    return {"commit": git("rev-parse", "--short", "HEAD"), "changed": changed,
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def train(task_name: str, arm_name: str, root: Path, extra: list[str]) -> int:
    """Train one arm into `<root>/<task>-<arm>` through the task's experiment module; a folder
    holding an unfinished run is resumed. `study.json` there lists each session's tree state
    (written also when the session is stopped by a signal)."""
    task, a = TASKS[task_name], arm(arm_name)
    module = importlib.import_module(task.module)
    out = run_folder(root, task.name, a.name)
    if (out / "config.json").is_file():
        argv = ["--resume", str(out)]
    else:
        argv = ["--variant", task.variant, "--arch", a.arch, "--out", str(out), *extra]
        if "--symbol-order" in module.parser().format_help():
            argv += ["--symbol-order", a.symbol_order]
        elif a.symbol_order != "circuit":
            module.ModelConfig = functools.partial(ModelConfig, symbol_order=a.symbol_order)
    note_path = out / "study.json"
    sessions = (read_json(note_path) or {}).get("sessions", [])
    session = {"argv": argv, "start": tree_state()}
    sys.argv = [task.module, *argv]
    try:
        module.main()
    finally:
        if out.is_dir():
            session["end"] = tree_state()
            session["status"] = run_status(out)
            note = {"task": task.name, "arm": a.name, "sessions": [*sessions, session]}
            note_path.write_text(json.dumps(note, indent=2) + "\n")
    model = load_config(out).get("model", {})
    if (model.get("arch"), model.get("symbol_order")) != (a.arch, a.symbol_order):
        raise RuntimeError(f"{out}/config.json has arch {model.get('arch')!r}, symbol order "
                           f"{model.get('symbol_order')!r}; the arm wants {a.arch!r}, "
                           f"{a.symbol_order!r}")
    return 0


def study(task_name: str, arms: list[str], root: Path, extra: list[str]) -> int:
    """Each arm in its own process, one after another; finished arms are skipped."""
    for name in arms:
        out = run_folder(root, task_name, name)
        if (load_results(out) or {}).get("finished"):
            print(f"{out}: finished, skipped", flush=True)
            continue
        cmd = [sys.executable, "-m", "experiments.symbol_order", "train", "--task", task_name,
               "--arm", name, "--root", str(root), "--", *extra]
        print("$", " ".join(cmd), flush=True)
        code = subprocess.run(cmd, check=False).returncode
        if code != 0:
            print(f"{out}: exit status {code}", flush=True)
            return code
    return 0


def report(root: Path, figures: Path, tasks: list[str], common: bool = True) -> int:
    """Draw `symbol-order-<task>.png` and print the arm and contrast tables of each task;
    with `common`, every arm is cut at the frame count all arms reached."""
    for name in tasks:
        task, runs = TASKS[name], load_arms(root, name)
        if not runs:
            print(f"{name}: no run folders under {root}")
            continue
        reached = {a: f"{r.frames:,.0f} ({r.status})" for a, r in runs.items()}
        print(f"{name}: frames reached per arm: {reached}")
        if common:
            upto = common_frames(runs)
            runs = {a: truncate(r, upto) for a, r in runs.items()}
            print(f"{name}: every arm cut at {upto:,.0f} frames (the furthest all reached)")
        path = draw_study(task, runs, figures / f"symbol-order-{name}.png")
        digits = 1 if task.solve is not None else 2
        print(f"## {task.title}\n\nwrote {path}\n\n{arm_table(task, runs, digits)}\n\n"
              f"{contrast_table(task, runs, digits=digits)}\n")
    return 0


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.symbol_order", description=description(__doc__))
    sub = p.add_subparsers(dest="command", required=True)
    names = [a.name for a in ARMS]
    helps = {"train": "train one arm on one task", "study": "train the arms one by one",
             "report": "figures and tables of the finished arms"}
    for command in ("train", "study", "report"):
        s = sub.add_parser(command, help=helps[command], description=helps[command])
        s.add_argument("--root", type=Path, default=ROOT, help="holds <task>-<arm> folders")
        if command == "train":
            s.add_argument("--task", required=True, choices=sorted(TASKS))
            s.add_argument("--arm", required=True, choices=names)
        elif command == "study":
            s.add_argument("--task", required=True, choices=sorted(TASKS))
            s.add_argument("--arms", nargs="+", default=names, choices=names)
        else:
            s.add_argument("--tasks", nargs="+", default=sorted(TASKS), choices=sorted(TASKS))
            s.add_argument("--figures", type=Path, default=FIGURES)
            s.add_argument("--whole", action="store_true",
                           help="use every record, not only up to the frames all arms reached")
    return p


def main() -> int:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    args = parser().parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    if extra and args.command == "report":
        raise ConfigError("report takes no experiment arguments after --")
    if args.command == "train":
        return train(args.task, args.arm, args.root, extra)
    if args.command == "study":
        return study(args.task, args.arms, args.root, extra)
    return report(args.root, args.figures, args.tasks, common=not args.whole)


if __name__ == "__main__":
    guarded(main)

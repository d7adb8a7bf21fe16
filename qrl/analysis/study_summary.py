"""A finished study arm's compact summary: what its results page needs, kept in the
repository (docs/results/data/<study>/<arm>.json) so every table and figure redraws without
the run folder.

Per run (an (lr, seed) pair): its seed and rate, the 100-episode training mean read at
POINTS evenly spaced env steps, the env steps at which that mean first reached each
threshold (CartPole: 195 and 475; null if never), the mean of its last 100 training
episodes, its final evaluation, its first 10 episodes' mean (random play) and the episode
count; per arm: the command, commit, machine, process and training wall time, parameter
count and step budget. About 0.5 kB per run.

A summary is data like a run folder: `read_summary` refuses a link, a special or oversized
file, wrong types or non-finite numbers with a one-line warning and returns None.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from qrl.analysis.learning_table import RANDOM_EPISODES, WINDOW, trailing_mean
from qrl.analysis.sample_complexity import first_reach
from qrl.analysis.study_arms import Arm
from qrl.errors import ConfigError
from qrl.train import safe_files
from qrl.train.runs import FINISHED, load_run, number, series

FORMAT = 1
POINTS = 40
CARTPOLE_THRESHOLDS = (195.0, 475.0)
MAX_BYTES = 8_000_000  # a summary of 1,000 runs is ~0.5 MB
MAX_RUNS = 5_000


def _round(x: float | None, digits: int = 2) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), digits)


def training_mean(frames: np.ndarray, returns: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """After each episode, the mean return of the last `window` episodes (fewer at first)."""
    sums = np.cumsum(np.concatenate([[0.0], returns]))
    ends = np.arange(1, returns.size + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def _lr_text(lr: float) -> str:
    """0.001 -> "1e-3"."""
    mantissa, exponent = f"{lr:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def summarize_folder(folder: Path, arm: Arm, process_wall: float | None = None,
                     machine: str | None = None, count_params: bool = True) -> dict[str, Any]:
    """The summary of `arm`'s finished run in `folder` (ValueError saying why there is
    none: not finished, or results that do not match the grid)."""
    run = load_run(folder)
    if run.status != FINISHED or not run.results:
        raise ValueError(f"{folder} is not a finished run ({run.frames:,.0f} steps per seed)")
    results = run.results
    last100 = [number(v) for v in results.get("mean_last100_return") or []]
    solved = [number(v) for v in results.get("solved_at_frames") or [None] * len(last100)]
    final = [number(v) for v in results.get("final_eval_return") or []]
    grid = run.config.get("grid")
    base = number(run.config.get("seed")) or 0
    if not isinstance(grid, list):
        agent = run.config.get("agent")
        agent = agent if isinstance(agent, dict) else {}
        lr = agent.get("learning_rate", agent.get("lr_start", agent.get("lr")))  # lr_start:
        # DQN's before its rename; lr: PPO's
        grid = [{"lr": lr, "seed": int(base) + k} for k in range(len(last100))]
    if len(grid) != len(last100) or len(solved) != len(last100) or None in last100:
        raise ValueError(f"{folder}: results.json does not match its grid")
    thresholds = CARTPOLE_THRESHOLDS if arm.env == "cartpole" else ()
    target = run.target_frames or run.frames
    marks = np.linspace(target / POINTS, target, POINTS)
    runs = []
    for k, (pair, value, at) in enumerate(zip(grid, last100, solved, strict=True)):
        pair = pair if isinstance(pair, dict) else {}
        lr = number(pair.get("lr"))
        seed = number(pair.get("seed"))
        frames, returns = (np.asarray(x, float) for x in series(run.metrics.get(k, [])))
        mean = training_mean(frames, returns)
        curve = [trailing_mean(frames, returns, m, reached=target) for m in marks]
        runs.append({
            "seed": int(base + k if seed is None else seed),
            "lr": _lr_text(lr) if lr else "default",
            "curve": [_round(c) for c in curve],
            "reach": [_round(first_reach(frames, mean, t), 0) for t in thresholds],
            "last100": _round(value, 3),
            "final_eval": _round(final[k] if k < len(final) else None, 3),
            "solved_at": _round(at, 0),
            "first10": _round(float(np.mean(returns[:RANDOM_EPISODES])), 3)
            if returns.size else None,
            "episodes": int(returns.size),
        })
    params = None
    if count_params:
        from qrl.analysis.minatar_games import model_params

        try:
            params = model_params(run.config)[0]
        except (KeyError, TypeError, ValueError):  # a config this version cannot build
            params = None
    resolved = run.config.get("resolved")
    sha = resolved.get("commit") if isinstance(resolved, dict) else None
    return {"format": FORMAT, "arm": arm.name, "group": arm.key, "env": arm.env,
            "game": arm.game, "command": arm.command(),
            "commit": str(sha)[:7] if isinstance(sha, str) and sha else None,
            "machine": machine, "process_wall_s": _round(process_wall, 1),
            "training_wall_s": _round(number(results.get("wall_s")), 1),
            "params": params, "target_steps": float(target), "window": WINDOW,
            "thresholds": list(thresholds), "marks": [float(m) for m in marks], "runs": runs}


def write_summary(folder: Path, arm: Arm, data: Path, process_wall: float | None = None,
                  machine: str | None = None, count_params: bool = True) -> Path:
    """Summarise the finished run in `folder` into `data/<arm>.json`; its path."""
    if machine is None:
        from qrl.train.runs import read_json

        info = read_json(folder.parent / "machine.json") or {}
        machine = info.get("machine") if isinstance(info.get("machine"), str) else None
    summary = summarize_folder(folder, arm, process_wall, machine, count_params)
    data.mkdir(parents=True, exist_ok=True)
    text = json.dumps(summary, separators=(",", ":")) + "\n"
    safe_files.write_text(data, f"{arm.name}.json.tmp", text)
    (data / f"{arm.name}.json.tmp").replace(data / f"{arm.name}.json")
    return data / f"{arm.name}.json"


def _finite_or_none(x: Any) -> bool:
    return x is None or number(x) is not None


def validate(summary: Any) -> dict[str, Any]:
    """`summary` if it is a well-formed summary (ValueError saying what is wrong)."""
    if not isinstance(summary, dict) or summary.get("format") != FORMAT:
        raise ValueError(f"not a format-{FORMAT} summary")
    for key in ("arm", "group", "env", "command"):
        if not isinstance(summary.get(key), str):
            raise ValueError(f"{key!r} is not text")
    for key in ("commit", "machine", "game"):
        if not (summary.get(key) is None or isinstance(summary.get(key), str)):
            raise ValueError(f"{key!r} is not text")
    for key in ("process_wall_s", "training_wall_s", "params"):
        if not _finite_or_none(summary.get(key)):
            raise ValueError(f"{key!r} is not a finite number")
    for key in ("target_steps", "window"):
        if number(summary.get(key)) is None:
            raise ValueError(f"{key!r} is not a finite number")
    marks, thresholds, runs = (summary.get(k) for k in ("marks", "thresholds", "runs"))
    for key, value in (("marks", marks), ("thresholds", thresholds)):
        if not isinstance(value, list) or len(value) > 1000 or any(number(v) is None
                                                                  for v in value):
            raise ValueError(f"{key!r} is not a list of finite numbers")
    if not isinstance(runs, list) or not 0 < len(runs) <= MAX_RUNS:
        raise ValueError(f"'runs' is not a list of 1 to {MAX_RUNS} runs")
    for i, run in enumerate(runs):
        if not isinstance(run, dict):
            raise ValueError(f"run {i} is not an object")
        curve, reach = run.get("curve"), run.get("reach")
        ok = (isinstance(run.get("seed"), int) and not isinstance(run.get("seed"), bool)
              and isinstance(run.get("lr"), str) and len(run["lr"]) < 20
              and isinstance(curve, list) and len(curve) == len(marks)
              and all(map(_finite_or_none, curve))
              and isinstance(reach, list) and len(reach) == len(thresholds)
              and all(map(_finite_or_none, reach))
              and number(run.get("last100")) is not None
              and all(_finite_or_none(run.get(k)) for k in ("final_eval", "solved_at",
                                                           "first10", "episodes")))
        if not ok:
            raise ValueError(f"run {i} has a wrong or non-finite field")
    return summary


def read_summary(data: Path, name: str) -> dict[str, Any] | None:
    """The validated summary `data/<name>.json`, or None (missing; or bad: a one-line
    warning on stderr)."""
    path = Path(data) / f"{name}.json"
    try:
        with safe_files.open_in(data, f"{name}.json", "rb") as f:
            raw = f.read(MAX_BYTES + 1)
        if len(raw) > MAX_BYTES:
            raise ValueError(f"larger than {MAX_BYTES:,} bytes")
        return validate(json.loads(raw))
    except FileNotFoundError:
        return None
    except (OSError, ConfigError, ValueError, RecursionError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"warning: skipped the summary {path}: {first}", file=sys.stderr)
        return None

"""What the peer side-by-sides share: qrl's CartPole run as a subprocess, a peer script's JSON
row, the learning curves (100-episode trailing means) and their figure.

Also the peers' venvs, made on first use. Used by benchmarks.cleanqrl_dqn,
benchmarks.cleanqrl_ppo and benchmarks.purejaxrl_ppo.
Episodes are (env step, return) pairs: a qrl row holds them per seed ({seed: [...]}), a
peer row per seed too or, for a one-seed process, as one list.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def venv_python(venv: Path, pins: Sequence[str]) -> Path:
    """A peer venv's interpreter, the venv made and filled with `pins` on first use only."""
    python = venv / "bin" / "python"
    stamp = venv / ".installed"
    if not stamp.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *pins], check=True)
        stamp.touch()
    return python


def consecutive(seeds: Sequence[int]) -> int:
    """The base seed of `seeds`, which qrl vmaps as base..base+n-1 (SystemExit otherwise)."""
    base = seeds[0]
    if list(seeds) != list(range(base, base + len(seeds))):
        raise SystemExit("--seeds must be consecutive (qrl vmaps seeds base..base+n-1)")
    return base


def run_qrl_cartpole(folder: Path, flags: Sequence[str], seeds: Sequence[int],
                     steps: int) -> dict[str, Any]:
    """`python -m experiments.cartpole FLAGS` with the seeds vmapped in one process, into
    `folder`: {"wall_s", "results", "metrics", "episodes"} or {"error": last stderr lines}."""
    from qrl.train.runs import load_metrics, series

    base = consecutive(seeds)
    cmd = [sys.executable, "-m", "experiments.cartpole", *flags, "--seeds", str(len(seeds)),
           "--seed", str(base), "--steps", str(steps), "--eval-every", "0", "--no-tensorboard",
           "--out", str(folder)]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode:
        return {"error": proc.stderr.strip().splitlines()[-3:]}
    metrics = load_metrics(folder)
    episodes = {str(base + k): [(int(f), float(r)) for f, r in zip(*series(recs), strict=True)]
                for k, recs in sorted(metrics.items())}
    return {"wall_s": wall, "results": json.loads((folder / "results.json").read_text()),
            "metrics": metrics, "episodes": episodes}


def run_peer_script(cmd: Sequence[str], peer: str, **context: Any) -> dict[str, Any]:
    """A peer script's last JSON line (plus its process wall), or an error row."""
    start = time.perf_counter()
    proc = subprocess.run(list(cmd), capture_output=True, text=True)
    wall = time.perf_counter() - start
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode or not rows:
        return {"peer": peer, **context, "error": proc.stderr.strip().splitlines()[-3:]}
    return dict(rows[-1], process_wall_s=round(wall, 2))


def curve(episodes: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, 100-episode trailing means) of one seed's (step, return) episodes."""
    from qrl.analysis.study_summary import training_mean

    steps = np.asarray([s for s, _ in episodes], float)
    return steps, training_mean(steps, np.asarray([r for _, r in episodes], float))


def seed_runs(row: Mapping[str, Any]) -> list:
    """A row's episodes, one list per seed."""
    eps = row["episodes"]
    return list(eps.values()) if isinstance(eps, Mapping) else [eps]


def plot_curves(rows: Sequence[Mapping[str, Any]], path: Path, names: Mapping[str, str],
                title: str, thresholds: Sequence[float] = ()) -> None:
    """Every side's per-seed learning curves, a colour per side (`names`: peer -> label)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    colors = {peer: f"C{i}" for i, peer in enumerate(names)}
    labelled: set[str] = set()
    for row in rows:
        if "error" in row:
            continue
        name = names[row["peer"]]
        for eps in seed_runs(row):
            ax.plot(*curve(eps), color=colors[row["peer"]], alpha=0.7,
                    label=None if name in labelled else name)
            labelled.add(name)
    for threshold in thresholds:
        ax.axhline(threshold, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("env steps")
    ax.set_ylabel("100-episode mean return")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

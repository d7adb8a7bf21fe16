"""The job grid of the paper's protocol: one job = one configuration, its seeds vmapped in one run.

Paper: the 12 hybrid variants and the classical network on Pong and Breakout, 5 seeds,
10,000,000 frames each (26 jobs, 130 runs). Smoke: the same grid at 20,000 frames, 2 seeds.
Extras: the CartPole D5D job and the O(10^4) classical-small network on both games.
"""

from __future__ import annotations

import shlex
import statistics
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from qrl.models.variants import PAPER_VARIANTS
from qrl.train.runs import FINISHED, INTERRUPTED, Run, run_status

ATARI = ("pong", "breakout")
ENTRY = {"pong": "experiments.atari", "breakout": "experiments.atari",
         "cartpole": "experiments.cartpole", "minatar": "experiments.minatar"}


@dataclass(frozen=True)
class Scale:
    """A protocol's budget: Atari frames, CartPole/MinAtar env steps, and seeds per job."""

    frames: int
    steps: int
    seeds: int


PROTOCOLS = {
    "paper": Scale(frames=10_000_000, steps=100_000, seeds=5),
    "smoke": Scale(frames=20_000, steps=2_000, seeds=2),
}
MAIN_GRID = tuple((v, g) for g in ATARI for v in (*PAPER_VARIANTS, "classical"))
EXTRAS_GRID = (("D5D", "cartpole"), *(("classical-small", g) for g in ATARI))


@dataclass(frozen=True)
class Job:
    """One training process: a variant on a game, `seeds` seeds vmapped, `frames` each."""

    variant: str
    game: str
    seeds: int
    frames: int

    @property
    def name(self) -> str:
        """The job's folder name, `<variant>-<game>`."""
        return f"{self.variant}-{self.game}"

    @property
    def module(self) -> str:
        """The training entry point (`python -m MODULE`)."""
        return ENTRY[self.game.split("-")[0]]

    @property
    def atari(self) -> bool:
        return self.game in ATARI

    def args(self, out: Path, resume: bool = False) -> list[str]:
        """The entry point's arguments: a fresh start, or `--resume DIR` (config from DIR)."""
        if resume:
            return ["--resume", str(out)]
        budget = "--frames" if self.atari else "--steps"
        args = ["--variant", self.variant]
        if self.atari:
            args += ["--game", self.game]
        return args + ["--seeds", str(self.seeds), budget, str(self.frames), "--out", str(out)]

    def command(self, out: Path, resume: bool = False, python: str | None = None) -> list[str]:
        """The whole command line (the current interpreter unless `python` is given)."""
        return [python or sys.executable, "-m", self.module, *self.args(out, resume)]


def grid_jobs(grid: Iterable[tuple[str, str]], scale: Scale) -> list[Job]:
    """Jobs of a (variant, game) grid at a protocol's scale."""
    return [Job(v, g, scale.seeds, scale.frames if g in ATARI else scale.steps) for v, g in grid]


def split_names(text: str | Sequence[str] | None) -> list[str] | None:
    """"a,b" or ["a", "b,c"] -> ["a", "b", "c"]; None stays None."""
    if text is None:
        return None
    parts = [text] if isinstance(text, str) else list(text)
    return [n.strip() for p in parts for n in p.split(",") if n.strip()]


def make_plan(protocol: str = "paper", *, extras: bool = False, extras_only: bool = False,
              only: str | Sequence[str] | None = None, games: str | Sequence[str] | None = None,
              frames: int | None = None, seeds: int | None = None) -> list[Job]:
    """The protocol's jobs, narrowed by variant (`only`) and game, with budgets overridden.

    `frames` overrides every job's budget (env steps for CartPole/MinAtar jobs).
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; valid: {', '.join(PROTOCOLS)}")
    if frames is not None and frames < 1:
        raise ValueError(f"--frames must be a positive number, got {frames}")
    if seeds is not None and seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    grid = () if extras_only else MAIN_GRID
    if extras or extras_only:
        grid += EXTRAS_GRID
    jobs = grid_jobs(grid, PROTOCOLS[protocol])
    only_names, game_names = split_names(only), split_names(games)
    for names, attr, flag in ((only_names, "variant", "--only"), (game_names, "game", "--games")):
        if names is None:
            continue
        known = {getattr(j, attr) for j in jobs}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"{flag}: {', '.join(unknown)} not in this plan; choose from "
                             f"{', '.join(sorted(known))} (add --extras for the extra jobs)")
        jobs = [j for j in jobs if getattr(j, attr) in names]
    return [replace(j, frames=frames or j.frames, seeds=seeds or j.seeds) for j in jobs]


def job_action(job: Job, out: Path) -> str:
    """What running the job would do now: "skip" (finished), "resume" or "start"."""
    status = run_status(out)
    if status == FINISHED:
        return "skip"
    return "resume" if status == INTERRUPTED else "start"


def plan_summary(jobs: Sequence[Job]) -> str:
    """'26 jobs, 130 runs (seeds x jobs), 1.3e9 Atari frames' style counts."""
    runs = sum(j.seeds for j in jobs)
    atari = sum(j.seeds * j.frames for j in jobs if j.atari)
    steps = sum(j.seeds * j.frames for j in jobs if not j.atari)
    text = f"{len(jobs)} jobs, {runs} runs (seeds vmapped per job), {atari:,} Atari frames"
    if steps:
        text += f", {steps:,} env steps"
    return text + " in total"


def format_plan(jobs: Sequence[Job], out_root: Path, python: str = "python") -> list[str]:
    """One line per job: name, action, seeds, budget and the command it runs; then the summary."""
    lines = []
    width = max((len(j.name) for j in jobs), default=0)
    for job in jobs:
        out = out_root / job.name
        action = job_action(job, out)
        cmd = shlex.join(job.command(out, action == "resume", python))
        lines.append(f"{job.name:<{width}}  {action:<6}  seeds={job.seeds}  "
                     f"{'frames' if job.atari else 'steps'}={job.frames}  {cmd}")
    lines.append(plan_summary(jobs))
    return lines


def measured_rate(run: Run) -> float | None:
    """A run's per-seed frames per second: median `fps` of its last records, else frames/wall_s."""
    fps = [float(r["fps"]) for recs in run.metrics.values() for r in recs[-20:]
           if isinstance(r.get("fps"), int | float) and r["fps"] > 0]
    if fps:
        return float(statistics.median(fps))
    results = run.results or {}
    frames, wall = results.get("frames"), results.get("wall_s")
    if isinstance(frames, int | float) and isinstance(wall, int | float) and wall > 0:
        return float(frames) / float(wall)
    return None


def estimate_hours(jobs: Sequence[Job], runs: Sequence[Run]) -> list[tuple[Job, Run | None,
                                                                             float | None]]:
    """(job, the measured run of the same variant and game, hours at its rate) for each job.

    With seeds vmapped, a job's time is its frames over the per-seed rate; a rate measured
    with fewer seeds than the job has is optimistic if the device was not saturated.
    """
    rated = {}
    for run in runs:
        rate = measured_rate(run)
        if rate is not None:
            rated.setdefault((run.variant, run.game), (run, rate))
    out = []
    for job in jobs:
        run, rate = rated.get((job.variant, job.game), (None, None))
        out.append((job, run, None if rate is None else job.frames / rate / 3600.0))
    return out


def format_estimate(rows: Sequence[tuple[Job, Run | None, float | None]]) -> list[str]:
    """One line per job (hours, or 'no measurement'), then the total over measured jobs."""
    lines = []
    width = max((len(j.name) for j, _, _ in rows), default=0)
    for job, run, hours in rows:
        if hours is None:
            lines.append(f"{job.name:<{width}}  no measurement (run it at smoke scale first)")
        else:
            rate = job.frames / hours / 3600
            lines.append(f"{job.name:<{width}}  {hours:8.1f} h  (rate {rate:,.0f} frames/s per "
                         f"seed, from {run.path} with {len(run.metrics)} seeds)")
    known = [h for _, _, h in rows if h is not None]
    lines.append(f"estimate: {sum(known):,.1f} device-hours for {len(known)} of {len(rows)} jobs "
                 "(one device per job)")
    return lines

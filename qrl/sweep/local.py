"""Run a plan's jobs on this machine: skip finished, resume interrupted, log each to job.log.

A job's command is injectable (`command(job, out, resume) -> argv`), so tests and other
launchers can run something other than the training entry points.
"""

from __future__ import annotations

import json
import os
import queue
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from qrl.sweep.plan import Job, job_action
from qrl.train.runs import FINISHED, load_results, run_status

CommandFn = Callable[[Job, Path, bool], list[str]]
LOG_NAME = "job.log"
STALE_NAMES = ("config.json", "results.json", "metrics", "checkpoints", "tb")
POLL_S = 15.0
BAR_FORMAT = "{l_bar}{bar}| {n:.2f}/{total} jobs [{elapsed}<{remaining}{postfix}]"
TEMPLATE_FIELDS = ("python", "module", "variant", "game", "seeds", "frames", "out", "mode", "args")


@dataclass(frozen=True)
class JobResult:
    """How one job went: its action (start/resume/skip), outcome and exit code."""

    job: Job
    out: Path
    action: str
    outcome: str  # "skipped" | "finished" | "failed" | "interrupted" | "not started"
    returncode: int | None = None
    wall_s: float = 0.0
    message: str = ""

    @property
    def failed(self) -> bool:
        return self.outcome == "failed"

    @property
    def stopped(self) -> bool:
        """Interrupted or not started because the sweep was stopped (resumable)."""
        return self.outcome in ("interrupted", "not started")


def default_command(job: Job, out: Path, resume: bool) -> list[str]:
    """The training entry point's command line, run by this interpreter."""
    return job.command(out, resume)


def template_command(template: str) -> CommandFn:
    """A command from a format string with {python} {module} {variant} {game} {seeds} {frames}
    {out} {mode} (start|resume) and {args} (the entry point's own arguments, shell-quoted)."""
    try:
        template.format(**dict.fromkeys(TEMPLATE_FIELDS, ""))
    except (KeyError, IndexError, ValueError) as err:
        raise ValueError(f"bad command template {template!r} ({err}); fields: "
                         f"{', '.join('{' + f + '}' for f in TEMPLATE_FIELDS)}") from None

    def command(job: Job, out: Path, resume: bool) -> list[str]:
        fields = {"python": shlex.quote(sys.executable), "module": job.module,
                  "variant": job.variant, "game": job.game, "seeds": job.seeds,
                  "frames": job.frames, "out": shlex.quote(str(out)),
                  "mode": "resume" if resume else "start",
                  "args": shlex.join(job.args(out, resume))}
        return shlex.split(template.format(**fields))

    return command


def last_line(path: Path) -> str:
    """The last non-empty line of a log, for the summary."""
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines()]
    except OSError:
        return ""
    lines = [ln for ln in lines if ln and not ln.startswith("# ")]
    return lines[-1][:160] if lines else ""


def set_aside(out: Path) -> list[str]:
    """Rename a dead attempt's files (config.json, metrics/, ...) to `NAME.stale-TIME` so a
    fresh start, which refuses a folder holding config.json, can use the folder."""
    if not (out / "config.json").exists():
        return []
    stamp = time.strftime("%Y%m%d-%H%M%S")
    moved = []
    for name in STALE_NAMES:
        path = out / name
        if path.exists():
            path.rename(out / f"{name}.stale-{stamp}")
            moved.append(f"{name}.stale-{stamp}")
    return moved


class Stopper:
    """A sweep's stop request: set by SIGINT/SIGTERM, passed on (as SIGINT) to every running
    job, which checkpoints and exits; jobs not yet started are not started."""

    def __init__(self) -> None:
        self.requested = threading.Event()
        self._procs: set[subprocess.Popen] = set()
        self._lock = threading.Lock()

    def __bool__(self) -> bool:
        return self.requested.is_set()

    def stop(self, *_: object) -> None:
        """Request the stop and pass SIGINT on (a second call: a second SIGINT, at once)."""
        self.requested.set()
        with self._lock:
            for proc in self._procs:
                if proc.poll() is None:
                    proc.send_signal(signal.SIGINT)

    def track(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.add(proc)

    def untrack(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)


def skipped(job: Job, out: Path) -> JobResult:
    """The result of a job found finished."""
    return JobResult(job, out, "skip", "skipped", message="already finished")


def execute_job(job: Job, out: Path, command: CommandFn | None = None,
                env: Mapping[str, str] | None = None,
                stopper: Stopper | None = None,
                cpus: Sequence[int] | None = None) -> JobResult:
    """Run one job to completion (or skip it), its output appended to `out/job.log`.

    With a `stopper`, the job runs in its own session (a terminal's Ctrl-C reaches only the
    sweep, which passes it on once) and is not started once a stop was requested. With
    `cpus`, the job runs on those cores only (`taskset`, where the machine has it).
    """
    out = Path(out)
    action = job_action(job, out)
    if action == "skip":
        return skipped(job, out)
    if stopper:
        return JobResult(job, out, action, "not started", message="the sweep was stopped")
    argv = pinned((command or default_command)(job, out, action == "resume"), cpus)
    out.mkdir(parents=True, exist_ok=True)
    log = out / LOG_NAME
    moved = set_aside(out) if action != "resume" else []
    start = time.monotonic()
    with log.open("a") as fh:
        if moved:
            fh.write(f"# set aside an earlier attempt that cannot be resumed: {', '.join(moved)}\n")
        fh.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {action}: {shlex.join(argv)}\n")
        fh.flush()
        try:
            proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL,
                                    env=None if env is None else dict(env),
                                    start_new_session=stopper is not None)
        except OSError as err:
            fh.write(f"could not start the job: {err}\n")
            return JobResult(job, out, action, "failed", None, time.monotonic() - start,
                             f"could not start: {err}")
        if stopper is not None:
            stopper.track(proc)
            if stopper:  # the stop came while it started
                proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait()
        finally:
            if stopper is not None:
                stopper.untrack(proc)
        fh.write(f"# exit {rc} after {time.monotonic() - start:.1f} s\n")
    wall = time.monotonic() - start
    if rc == 0 and run_status(out) == FINISHED:
        return JobResult(job, out, action, "finished", rc, wall)
    if stopper and rc != 0:
        return JobResult(job, out, action, "interrupted", rc, wall,
                         "stopped by a signal; run the same command again to resume it")
    if rc == 0:
        return JobResult(job, out, action, "failed", rc, wall,
                         f"exited 0 but {out / 'results.json'} does not say finished")
    tail = last_line(log)
    return JobResult(job, out, action, "failed", rc, wall,
                     f"exit {rc}; see {log}" + (f": {tail}" if tail else ""))


def job_env(parallel: int, device: str | None) -> dict[str, str] | None:
    """The job's environment: one GPU per job if given, no JAX preallocation when sharing."""
    if parallel <= 1 and device is None:
        return None
    env = dict(os.environ)
    if parallel > 1:
        env.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    if device is not None:
        env["CUDA_VISIBLE_DEVICES"] = device
    return env


def usable_cores() -> list[int]:
    """The cores this process may run on."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(os.cpu_count() or 1))


def job_cpus(slot: int, parallel: int, device: str | None,
             cores: Sequence[int] | None = None) -> list[int] | None:
    """The one core CPU-only job `slot` runs on when the running jobs fill the cores evenly
    (a multiple of their count), else None (all cores, the OS balances). XLA's CPU client
    takes every core it may run on (in jax 0.10.2 `--xla_cpu_multi_thread_eigen=false` does
    not stop it: a conv used 1.6 of 2 cores with it, 1.0 pinned), so jobs sharing the cores
    without pinning oversubscribe them."""
    cores = list(cores if cores is not None else usable_cores())
    if device is not None or parallel < 2 or parallel < len(cores) or parallel % len(cores):
        return None
    return [cores[slot % len(cores)]]


def pinned(argv: list[str], cpus: Sequence[int] | None) -> list[str]:
    """`argv` run on `cpus` only (via taskset; unchanged without cpus or taskset)."""
    if not cpus or shutil.which("taskset") is None:
        return argv
    return ["taskset", "-c", ",".join(str(c) for c in cpus), *argv]


def run_local(jobs: Sequence[Job], out_root: str | Path, command: CommandFn | None = None,
              parallel: int = 1, devices: Sequence[str] | None = None,
              progress: bool = True, poll_s: float = POLL_S) -> list[JobResult]:
    """Run every job (K at a time), one overall progress bar; results in plan order.

    With `devices`, each running job sees only one of them (CUDA_VISIBLE_DEVICES), in turn.
    A failing job is reported and the others go on. Every `poll_s` seconds the bar adds the
    running jobs' progress, read from the tails of their metrics files.
    """
    from tqdm.auto import tqdm

    if parallel < 1:
        raise ValueError(f"--parallel must be at least 1, got {parallel}")
    out_root = Path(out_root)
    slots: queue.Queue = queue.Queue()
    for k in range(parallel):
        slots.put((k, devices[k % len(devices)] if devices else None))

    results = {job.name: skipped(job, out_root / job.name) for job in jobs
               if job_action(job, out_root / job.name) == "skip"}
    unfinished = len(jobs) - len(results)  # started or waiting
    counting = threading.Lock()
    stopper = Stopper()

    def one(job: Job) -> JobResult:
        slot, device = slots.get()
        nonlocal unfinished
        try:  # the last jobs of a sweep share the machine with fewer others
            sharing = min(parallel, unfinished)
            return execute_job(job, out_root / job.name, command, job_env(sharing, device),
                               stopper, job_cpus(slot, sharing, device))
        finally:
            with counting:
                unfinished -= 1
            slots.put((slot, device))

    with tqdm(total=len(jobs), desc="sweep", unit="job", disable=not progress, file=sys.stderr,
              bar_format=BAR_FORMAT) as bar, ThreadPoolExecutor(parallel) as pool, \
            forward_signals(stopper):
        futures = {pool.submit(one, job): job for job in jobs if job.name not in results}
        pending = set(futures)
        show_progress(bar, results, [], out_root)
        while pending:
            done, pending = wait(pending, timeout=poll_s, return_when=FIRST_COMPLETED)
            for future in done:
                result = future.result()
                results[result.job.name] = result
                if result.failed:
                    bar.write(f"FAILED {result.job.name}: {result.message}", file=sys.stderr)
            running = [futures[f] for f in pending if f.running()]
            show_progress(bar, results, running, out_root)
    return [results[j.name] for j in jobs]


@contextmanager
def forward_signals(stopper: Stopper):
    """SIGINT/SIGTERM call `stopper.stop` while inside (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield stopper
        return
    previous = {sig: signal.signal(sig, stopper.stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopper
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def last_frames(path: Path, tail_bytes: int = 8192) -> float | None:
    """The `frames` of the last complete record of a metrics file (reads only its tail)."""
    try:
        with path.open("rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - tail_bytes))
            lines = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            frames = json.loads(line).get("frames")
        except (ValueError, AttributeError):
            continue
        if isinstance(frames, int | float):
            return float(frames)
    return None


def job_progress(job: Job, out: Path) -> float:
    """The fraction of a running job's frames its slowest seed has reached (0 to 1)."""
    done = [last_frames(p) for p in (out / "metrics").glob("seed*.jsonl")]
    done = [d for d in done if d is not None]
    return min(1.0, min(done) / job.frames) if done and job.frames > 0 else 0.0


def show_progress(bar, results: Mapping[str, JobResult], running: Sequence[Job],
                  out_root: Path) -> None:
    """Jobs done plus the fractions of the running ones, and the failure count."""
    partial = sum(job_progress(job, out_root / job.name) for job in running)
    bar.n = round(len(results) + partial, 2)
    bar.set_postfix(running=len(running), failed=sum(r.failed for r in results.values()),
                    refresh=False)
    bar.refresh()


def mean_return(out: Path) -> float | None:
    """Mean over seeds of results.json's `mean_last100_return` (None if absent)."""
    results = load_results(out) or {}
    values = results.get("mean_last100_return")
    if isinstance(values, int | float):
        return float(values)
    if isinstance(values, list):
        nums = [float(v) for v in values if isinstance(v, int | float)]
        return sum(nums) / len(nums) if nums else None
    return None


def format_wall(seconds: float) -> str:
    """'42 s', '12.5 min' or '3.2 h' ('-' for a job that did not run)."""
    if not seconds:
        return "-"
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def summary_table(results: Sequence[JobResult]) -> str:
    """A plain-text table: job, action, outcome, wall time, mean last-100 return, note."""
    rows = [("job", "action", "outcome", "wall", "return", "note")]
    for r in results:
        ret = mean_return(r.out)
        rows.append((r.job.name, r.action, r.outcome,
                     format_wall(r.wall_s),
                     f"{ret:.2f}" if ret is not None else "-", r.message))
    widths = [max(len(row[i]) for row in rows) for i in range(5)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row[:5], widths, strict=True))
             + ("  " + row[5] if row[5] else "") for row in rows]
    counts = {o: sum(r.outcome == o for r in results) for o in ("finished", "skipped", "failed")}
    lines.append(f"{len(results)} jobs: {counts['finished']} finished, {counts['skipped']} "
                 f"skipped (already finished), {counts['failed']} failed")
    stopped = sum(r.stopped for r in results)
    if stopped:
        lines[-1] += (f", {stopped} interrupted or not started (stopped by a signal: run the "
                      "same command again to continue)")
    return "\n".join(lines)

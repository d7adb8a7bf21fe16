"""Run a plan's jobs on a Ray cluster, one job per Ray task with its CPU/GPU needs declared.

Ray is an optional extra (`pip install 'qrl[cluster]'`) imported only here, when asked for.
Every node must have qrl installed and see the output folder (a shared filesystem): each task
decides skip/resume/start from the job folder as that node sees it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from qrl.sweep.local import (
    BAR_FORMAT,
    POLL_S,
    CommandFn,
    JobResult,
    execute_job,
    show_progress,
)
from qrl.sweep.plan import Job


def import_ray() -> ModuleType:
    """The ray module, or one clear error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ValueError("--ray-address needs Ray, which is not installed: "
                         "pip install 'qrl[cluster]' (or pip install 'ray[default]')") from None
    return ray


def ray_job(job: Job, out: Path, command: CommandFn | None, share_gpu: bool) -> JobResult:
    """The body of one Ray task: run the job with the node's environment (Ray sets its GPUs)."""
    env = dict(os.environ)
    if share_gpu:
        env.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    return execute_job(job, out, command, env)


def run_ray(jobs: Sequence[Job], out_root: str | Path, address: str = "auto",
            cpus_per_job: float = 1.0, gpus_per_job: float = 0.0,
            command: CommandFn | None = None, progress: bool = True,
            init_kwargs: dict[str, Any] | None = None, poll_s: float = POLL_S) -> list[JobResult]:
    """Submit every job as a Ray task (`address`: "auto", "HOST:PORT" or "local"); plan order.

    A job that fails, or whose task dies, is reported without stopping the others.
    """
    from tqdm.auto import tqdm

    if cpus_per_job <= 0 or gpus_per_job < 0:
        raise ValueError(f"--cpus-per-job must be > 0 and --gpus-per-job >= 0, "
                         f"got {cpus_per_job} and {gpus_per_job}")
    ray = import_ray()
    out_root = Path(out_root).resolve()
    started_here = not ray.is_initialized()
    if started_here:
        kwargs = dict(init_kwargs or {})
        if address == "local":  # a Ray started here listens on loopback, not the network
            kwargs.setdefault("_node_ip_address", "127.0.0.1")
        try:
            ray.init(address=address, **kwargs)
        except ConnectionError as err:
            raise ValueError(f"could not reach a Ray cluster at {address!r} ({err}); start one "
                             "with `ray start --head` or give --ray-address HOST:PORT") from None
    try:
        task = ray.remote(num_cpus=cpus_per_job, num_gpus=gpus_per_job)(ray_job)
        share_gpu = 0 < gpus_per_job < 1
        refs = {task.remote(job, out_root / job.name, command, share_gpu): job for job in jobs}
        results: dict[str, JobResult] = {}
        pending = list(refs)
        with tqdm(total=len(jobs), desc="sweep (ray)", unit="job", disable=not progress,
                  file=sys.stderr, bar_format=BAR_FORMAT) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1, timeout=poll_s)
                for ref in done:
                    job = refs[ref]
                    try:
                        result = ray.get(ref)
                    except Exception as err:  # a dead worker or node: report, keep going
                        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
                        result = JobResult(job, out_root / job.name, "start", "failed",
                                           message=f"ray task failed: {type(err).__name__} "
                                                   f"{first}"[:200])
                    results[job.name] = result
                    if result.failed:
                        bar.write(f"FAILED {job.name}: {result.message}", file=sys.stderr)
                show_progress(bar, results, [refs[r] for r in pending], out_root)
        return [results[j.name] for j in jobs]
    finally:
        if started_here:
            ray.shutdown()

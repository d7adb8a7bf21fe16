"""`python -m experiments.sweep --protocol paper|smoke [--dry-run] [--out DIR]`: the paper's runs.

One job = one configuration (variant x game) with its seeds vmapped in one process, in
`OUT/<variant>-<game>`. Finished jobs are skipped and interrupted ones resumed, so the same
command continues a sweep. Jobs run here one at a time (or `--parallel K`), or on a Ray
cluster with `--ray-address auto|HOST:PORT`. Exit 1 if any job failed, 2 on bad input,
130 when stopped by Ctrl-C or SIGTERM (running jobs checkpoint; run the same command again).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments._cli import HelpFormatter
from qrl.sweep.plan import (
    PROTOCOLS,
    estimate_hours,
    format_estimate,
    format_plan,
    make_plan,
    split_names,
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m experiments.sweep", description=__doc__,
                                formatter_class=HelpFormatter)
    p.add_argument("--protocol", choices=tuple(PROTOCOLS), default="paper",
                   help="paper: 10M frames, 5 seeds; smoke: 20k frames, 2 seeds")
    p.add_argument("--extras", action="store_true",
                   help="add the CartPole D5D job and classical-small on Pong and Breakout")
    p.add_argument("--extras-only", action="store_true", help="only the extra jobs")
    p.add_argument("--only", action="append", default=None, metavar="VARIANTS",
                   help="comma-separated variants to keep, e.g. D10Q,classical")
    p.add_argument("--games", action="append", default=None, metavar="GAMES",
                   help="comma-separated games to keep, e.g. pong")
    p.add_argument("--frames", type=int, default=None,
                   help="budget per seed for every job (env steps for CartPole)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per job")
    p.add_argument("--out", default=None, help="sweep folder (left out: runs/<protocol>)")
    p.add_argument("--dry-run", action="store_true", help="print the plan, run nothing")
    p.add_argument("--estimate-from", default=None, metavar="DIR",
                   help="print device-hours for the plan from the throughput of runs in DIR")
    p.add_argument("--parallel", type=int, default=1, metavar="K", help="jobs at a time here")
    p.add_argument("--devices", default=None,
                   help="comma-separated GPU ids; each local job sees one (CUDA_VISIBLE_DEVICES)")
    p.add_argument("--ray-address", default=None,
                   help="run on Ray: auto, HOST:PORT, or local (needs qrl[cluster])")
    p.add_argument("--cpus-per-job", type=float, default=1.0, help="Ray CPUs per job")
    p.add_argument("--gpus-per-job", type=float, default=0.0,
                   help="Ray GPUs per job (1 for the paper's runs; fractions share a GPU)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--command-template", default=None, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Print, estimate or run the plan."""
    args = parse_args(argv)
    out_root = Path(args.out or f"runs/{args.protocol}")
    try:
        jobs = make_plan(args.protocol, extras=args.extras, extras_only=args.extras_only,
                         only=args.only, games=args.games, frames=args.frames, seeds=args.seeds)
        command = None
        if args.command_template:
            from qrl.sweep.local import template_command
            command = template_command(args.command_template)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.estimate_from:
        from qrl.train.runs import find_runs
        print("\n".join(format_estimate(estimate_hours(jobs, find_runs(args.estimate_from)))))
        return 0
    if args.dry_run:
        print("\n".join(format_plan(jobs, out_root)))
        return 0
    try:
        if args.ray_address:
            from qrl.sweep.ray_runner import run_ray
            results = run_ray(jobs, out_root, args.ray_address, args.cpus_per_job,
                              args.gpus_per_job, command, progress=not args.no_progress)
        else:
            from qrl.sweep.local import run_local
            results = run_local(jobs, out_root, command, args.parallel,
                                split_names(args.devices), progress=not args.no_progress)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    from qrl.sweep.local import summary_table
    print(summary_table(results))
    if any(r.stopped for r in results):
        return 130
    return 1 if any(r.failed for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())

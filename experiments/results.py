"""Rerun the CPU-sized headline rows from the current commit and rewrite their tables in
docs/results/ (`make results`).

    python -m experiments.results                      # all rows, ~6.5 minutes on 2 cores
    python -m experiments.results --only cartpole      # one table's rows (or a row key)
    python -m experiments.results --quick              # tiny budgets, pages in a temp copy

Rows: CartPole D5D and mlp (5 seeds x 100k steps), MinAtar Breakout C5Q and the classical
`minatar` network (3 seeds x 60k), the gradient-variance study (2-12 qubits, 200 draws),
each the real CLI with its defaults (no engine flags). Run folders go to
runs/results/<commit>/<row>; a row whose folder already holds a finished run is read, not
rerun. A table is rewritten once all of its rows have run (with --quick, from those that
have). Each page's table between `<!-- results:NAME -->` and `<!-- /results:NAME -->` is
rewritten with the commit, the machine and the wall times; nothing else on the page changes.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiments._cli import Parser, guarded
from qrl.analysis.results_pages import (
    ROWS,
    TABLES,
    finished,
    machine,
    save_timing,
    select,
    write_pages,
)
from qrl.errors import ConfigError

DOCS = Path(__file__).resolve().parents[1] / "docs" / "results"


def commit() -> str:
    """The checkout's short commit, "+dirty" when the working tree has changes."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, text=True, capture_output=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


def parser() -> Parser:
    keys = [r.key for r in ROWS]
    p = Parser(prog="python -m experiments.results", description=__doc__,
               formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", nargs="+", metavar="ROW",
                   help=f"tables ({', '.join(TABLES)}) or rows ({', '.join(keys)}); default: all")
    p.add_argument("--quick", action="store_true",
                   help="tiny budgets (1,000 steps, 1 MinAtar seed, 2 gradient-variance sizes); "
                        "pages go to a temp copy unless --docs is given")
    p.add_argument("--runs", type=Path,
                   help="folder for the run folders (default: runs/results/<commit>, with "
                        "--quick a temp folder)")
    p.add_argument("--docs", type=Path,
                   help="the docs/results folder to rewrite (default: this checkout's)")
    return p


def run_row(row, runs: Path, quick: bool) -> None:
    """Run one row's command into runs/<key> (unless finished there) and record its time."""
    out = runs / row.key
    if finished(out, row):
        print(f"[results] {row.key}: reusing the finished run in {out}", file=sys.stderr)
        return
    if out.exists():
        shutil.rmtree(out)  # an unfinished earlier attempt of this row
    argv = [sys.executable, "-m", row.module, *row.argv(quick), "--out", str(out)]
    print(f"[results] {row.key}: {row.command(quick)}", file=sys.stderr, flush=True)
    start = time.perf_counter()
    done = subprocess.run(argv)
    wall = time.perf_counter() - start
    save_timing(runs, row, row.command(quick), wall, done.returncode)
    if done.returncode != 0:
        raise RuntimeError(f"{row.command(quick)} exited with {done.returncode}")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    rows = select(args.only)
    rev = commit()
    runs = args.runs or (Path(tempfile.mkdtemp(prefix="qrl-results-runs-")) if args.quick
                         else Path("runs") / "results" / rev)
    if runs.exists() and not runs.is_dir():
        raise ConfigError(f"--runs {runs} is a file; give a folder")
    runs.mkdir(parents=True, exist_ok=True)
    docs = args.docs
    if docs is None and args.quick:
        docs = Path(tempfile.mkdtemp(prefix="qrl-results-docs-")) / "results"
        shutil.copytree(DOCS, docs)
    docs = docs or DOCS
    if not docs.is_dir():
        raise ConfigError(f"--docs {docs} is not a folder of results pages")
    for row in rows:
        run_row(row, runs, args.quick)
    header = (f"Measured by `make results`{' --quick (tiny budgets)' if args.quick else ''} "
              f"at commit {rev} on {machine()}; wall (process) includes compilation, a "
              f"training's `results.json` wall is the training alone. Run folders: "
              f"`{runs if not runs.is_absolute() else runs.name}`.")
    written = write_pages(docs, rows, runs, args.quick, header, partial=args.quick)
    for page in written:
        print(f"[results] rewrote {page}", file=sys.stderr)
    for table in dict.fromkeys(r.table for r in rows):
        if not any(p.name == next(r.page for r in ROWS if r.table == table) for p in written):
            print(f"[results] left the {table} table as it was: not all of its rows have run "
                  f"in {runs} (run them, or --only {table})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    guarded(main)

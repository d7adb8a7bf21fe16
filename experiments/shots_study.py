"""`python -m experiments.shots_study LABEL=RUN_DIR ... [--figure FILE]`: the finite-shots
table (markdown on stdout) and figure of the given run folders."""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments._cli import Parser, description, guarded
from qrl.analysis.shots_study import figure, markdown, row
from qrl.errors import ConfigError


def main() -> int:
    p = Parser(prog="python -m experiments.shots_study", description=description(__doc__))
    p.add_argument("runs", nargs="+", help="LABEL=RUN_DIR, e.g. N=100=runs/shots-100")
    p.add_argument("--figure", type=Path, help="write the figure here (PNG)")
    args: argparse.Namespace = p.parse_args()
    runs = []
    for item in args.runs:
        label, sep, path = item.rpartition("=")
        if not sep or not (Path(path) / "results.json").exists():
            raise ConfigError(f"expected LABEL=RUN_DIR of a finished run, got {item!r}")
        runs.append((Path(path), label))
    print(markdown([row(run, label) for run, label in runs]), end="")
    if args.figure:
        print(figure(runs, args.figure))
    return 0


if __name__ == "__main__":
    guarded(main)

"""`python -m experiments.learning_table RUN [RUN ...]`: how far runs have learned, as a
Markdown table (random play, 100-episode means at frame marks, evaluations)."""

from __future__ import annotations

from pathlib import Path

from experiments._cli import Parser, guarded
from qrl.analysis.learning_table import learning_row, markdown
from qrl.errors import ConfigError


def main() -> int:
    p = Parser(prog="python -m experiments.learning_table", description=__doc__.splitlines()[0])
    p.add_argument("runs", type=Path, nargs="+", help="run folders")
    p.add_argument("--marks", type=float, nargs="+", default=[5e5, 1e6, 2e6, 3e6],
                   help="frame counts for the 100-episode means")
    args = p.parse_args()
    for run in args.runs:
        if not (run / "config.json").is_file():
            raise ConfigError(f"no run folder at {run} (missing config.json); check the path")
    marks = tuple(args.marks)
    print(markdown([learning_row(run, marks) for run in args.runs], marks))
    return 0


if __name__ == "__main__":
    guarded(main)

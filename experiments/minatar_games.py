"""`python -m experiments.minatar_games RUNS`: the MinAtar-games table (per game and model:
parameters, wall time, 100-episode means at the end and final evaluations per seed) from
the finished run folders under RUNS. The figures come from `experiments.figures RUNS`."""

from __future__ import annotations

import sys
from pathlib import Path

from experiments._cli import Parser, description, guarded
from qrl.analysis.minatar_games import game_rows, markdown
from qrl.errors import ConfigError


def main() -> int:
    p = Parser(prog="python -m experiments.minatar_games", description=description(__doc__))
    p.add_argument("root", type=Path, help="folder holding the run folders")
    args = p.parse_args()
    if not args.root.is_dir():
        raise ConfigError(f"{args.root} is not a folder; give the folder of the run folders")
    rows, notes = game_rows(args.root)
    print(markdown(rows))
    for note in notes:
        print(f"note: {note}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    guarded(main)

"""`python -m experiments.figures RUNS --out figures/`: the paper's figures from run folders.

Run folders are found under RUNS by their config.json, whatever subset of the protocol
exists: Breakout and Pong (the 12 hybrid variants against the classical network), CartPole
D5D, the O(10^4) classical-small network on Pong and Breakout, and the gradient-variance
study (a CSV with columns family, qubits, variance, stderr). Missing runs are listed. The
figures themselves are drawn by `qrl.analysis.figures`.
"""

from __future__ import annotations

import argparse
import sys

from qrl.analysis.figures import format_report, make_figures
from qrl.train.plots import DEFAULT_SMOOTH, SPREADS


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m experiments.figures", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", help="folder holding run folders (searched recursively)")
    p.add_argument("--out", default="figures", help="output folder (default %(default)s)")
    p.add_argument("--smooth", type=int, default=DEFAULT_SMOOTH,
                   help="rolling mean over this many episodes (default %(default)s)")
    p.add_argument("--spread", choices=SPREADS, default="std", help="band over seeds")
    p.add_argument("--gradient-variance", default=None, metavar="PATH",
                   help="the study's CSV or its folder (default: searched under root)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Regenerate the figures; exit 2 if the root folder does not exist."""
    args = parse_args(argv)
    try:
        report = make_figures(args.root, args.out, args.smooth, args.spread,
                              args.gradient_variance)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("\n".join(format_report(report)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

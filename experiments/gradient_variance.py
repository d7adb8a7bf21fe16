"""The gradient-variance (barren plateau) study: the paper's Fig. "Variance of Gradients".

    python -m experiments.gradient_variance --qubits 2 4 6 8 10 12 --samples 200 --out runs/gradvar

For each family and qubit count: the variance over random parameters (and random encoder
inputs, for the hybrid circuits) of d<Z_0>/d(theta), theta the first trainable weight
(`--param first`) or every trainable weight with the variances averaged (`--param all`).
Writes gradient_variance.{csv,json,png} to --out; `--depth-sweep D1 D2 ...` also measures how
deep the McClean circuits must be to reach the 2-design limit (depth_sweep.{csv,png}).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from experiments._cli import Parser as CLIParser
from experiments._cli import description
from qrl.studies.gradient_variance_report import plot_depth_sweep, plot_variance, write_csv

DEFAULT_QUBITS = [2, 4, 6, 8, 10, 12]
DEFAULT_FAMILIES = ["mcclean", "paper", "released"]
DEFAULT_DEPTH = "auto"
PROG = "gradient_variance"


class Parser(CLIParser):
    """argparse that reports a bad argument in one line on stderr and exits 2 (defaults
    shown in --help)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        fail(message)


def fail(message: str) -> None:
    """One clear line on stderr, exit status 2."""
    sys.stderr.write(f"{PROG}: error: {message}\n")
    raise SystemExit(2)


def parse_depth(text: str) -> int | str:
    """A positive layer count or "auto" (depth_for(n) per qubit count)."""
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a layer count or 'auto', got {text!r}") \
            from None
    return value


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The command line."""
    p = Parser(prog=f"python -m experiments.{PROG}", description=description(__doc__))
    p.add_argument("--qubits", type=int, nargs="+", default=DEFAULT_QUBITS)
    p.add_argument("--samples", type=int, default=200, help="random draws per qubit count")
    p.add_argument("--depth", type=parse_depth, default=DEFAULT_DEPTH,
                   help="McClean layers: a number, or 'auto' (enough to reach the 2-design "
                        "limit, growing with the qubit count)")
    p.add_argument("--families", nargs="+", default=DEFAULT_FAMILIES,
                   help="mcclean, paper, released, paper_pooled")
    p.add_argument("--param", default="first", help="first (the first trainable weight) or all")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--diff", default="adjoint", help="adjoint, parameter_shift or backprop")
    p.add_argument("--boot", type=int, default=200, help="bootstrap resamples for the errors")
    p.add_argument("--depth-sweep", type=int, nargs="*", default=[], metavar="DEPTH",
                   help="also sweep McClean depths at --sweep-qubits")
    p.add_argument("--sweep-qubits", type=int, nargs="+", default=None,
                   help="qubit counts of the depth sweep (left out: those of --qubits)")
    p.add_argument("--out", type=Path, default=Path("runs/gradvar"))
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def validate(args: argparse.Namespace) -> None:
    """Turn every bad setting into one ValueError line before any work starts."""
    from qrl.studies.gradient_variance import check_study

    depth = 1 if args.depth == "auto" else args.depth
    check_study(args.families, args.qubits, args.samples, depth, args.param, args.diff,
                args.boot)
    if args.depth_sweep:
        check_study(["mcclean"], args.sweep_qubits or args.qubits, args.samples,
                    min(args.depth_sweep), args.param, args.diff, args.boot)


def machine() -> str:
    """A one-line description of the host and JAX device."""
    import jax

    dev = jax.devices()[0]
    return f"{dev.platform} | {platform.machine()} x{os.cpu_count()} | jax {jax.__version__}"


def main(argv: Sequence[str] | None = None) -> None:
    """Run the study and write its CSV, JSON and figure."""
    args = parse_args(argv)
    try:
        validate(args)
    except ValueError as err:
        fail(str(err))
    from qrl.studies.gradient_variance import (
        depth_for,
        depth_sweep,
        fit_families,
        run_study,
        two_design_variance,
    )

    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    rows = run_study(args.families, args.qubits, args.samples, args.depth, args.param,
                     args.seed, args.diff, args.boot, progress=not args.no_progress)
    fits = fit_families(rows)
    seconds = time.perf_counter() - start
    write_csv(args.out / "gradient_variance.csv", rows)
    mcclean_q = sorted({r["qubits"] for r in rows if r["family"] == "mcclean"})
    summary = {
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "mcclean_depths": {str(n): (depth_for(n) if args.depth == "auto" else args.depth)
                           for n in mcclean_q},
        "fits": fits,
        "two_design": {str(n): float(two_design_variance(n, args.param)) for n in mcclean_q},
        "two_design_formula": ("d / (3 (d^2 - 1)), d = 2^n" if args.param == "first" else
                               "d^2 / (2 (d^2 - 1) (d + 1)), d = 2^n: a mid-circuit parameter; "
                               "only approximate for the mean over all parameters"),
        "reference_slope": -1.0,
        "rows": rows,
        "seconds": round(seconds, 1),
        "machine": machine(),
    }
    if args.depth_sweep:
        sweep = depth_sweep(args.sweep_qubits or args.qubits, args.depth_sweep, args.samples,
                            args.param, args.seed, args.boot, progress=not args.no_progress)
        write_csv(args.out / "depth_sweep.csv", sweep)
        plot_depth_sweep(sweep, args.out / "depth_sweep.png")
        summary["depth_sweep"] = sweep
    (args.out / "gradient_variance.json").write_text(json.dumps(summary, indent=1) + "\n")
    plot_variance(rows, fits, args.param, args.out / "gradient_variance.png")
    for family, fit in fits.items():
        print(f"{family:>13}: log2 variance slope {fit['slope']:+.3f} ± {fit['slope_se']:.3f} "
              f"per qubit over {fit['qubits']} (reduced chi2 {fit['chi2_red']:.2f})")
    print(f"study took {seconds:.1f} s; wrote {args.out}/gradient_variance.{{csv,json,png}}")


if __name__ == "__main__":
    main()

"""Shared helpers of the peer benchmarks: read a workload, time a call, print a JSON row."""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

ROTATIONS = ("rx", "ry", "rz")


def load(path: str | Path) -> dict:
    """A workload written by `python -m benchmarks.workload`."""
    return json.loads(Path(path).read_text())


def as_exponents(work: dict) -> list[list[float]]:
    """Each sample's parametric gate values as Pauli-power exponents (rotations t -> t / pi)."""
    out = []
    for row in work["values"]:
        out.append([v / math.pi if name in ROTATIONS else v
                    for (name, _), v in zip(work["gates"], row, strict=True) if v is not None])
    return out


def median_time(fn, repeats: int) -> float:
    """Median wall time of fn()."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def check(got, expected, name: str, atol: float = 2e-4) -> float:
    """Largest readout difference to qrl's; raises if it exceeds atol."""
    err = max(abs(float(g) - float(e)) for gr, er in zip(got, expected, strict=True)
              for g, e in zip(gr, er, strict=True))
    if err > atol:
        raise SystemExit(f"{name}: readouts differ from qrl's by {err:.2e} (> {atol})")
    return err


def emit(**row) -> None:
    """One JSON line on stdout."""
    print(json.dumps(row), flush=True)

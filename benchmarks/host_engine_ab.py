"""The host engine at another commit against this checkout's, in one process, interleaved
(so that a drifting machine hits both alike): readouts and gradients as a model calls them.

    python -m benchmarks.host_engine_ab --rev 45c26cd --batch 32 4 1
    python -m benchmarks.host_engine_ab --rev 45c26cd --circuit D5D --seeds 5

The old engine's three files (host_engine.py, host_ffi.py, host_kernels.py) are read with
`git show REV:...` into a temporary folder and imported under other names, with their FFI
targets renamed; their numba cache lives in that folder, so the old handlers compile first
(minutes). Prints one JSON line per batch: best and median ms of each, and the largest
difference of the two engines' outputs (float rounding only).
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.simulator import machine
from qrl.quantum import build_circuit, host_engine

CIRCUITS = {"C5Q": ("paper", 5, 3, "Q"), "D5D": ("paper", 5, 2, "D")}
_FILES = ("host_kernels", "host_ffi", "host_engine")


def old_engine(rev: str, folder: Path):
    """host_engine as of `rev`, importable beside this checkout's."""
    root = Path(__file__).resolve().parents[1]
    for name in _FILES:
        text = subprocess.run(["git", "show", f"{rev}:qrl/quantum/{name}.py"], cwd=root,
                              capture_output=True, text=True, check=True).stdout
        for other in _FILES:
            text = text.replace(f"from qrl.quantum import {other} as", f"import old_{other} as")
            text = text.replace(f"from qrl.quantum.{other} import", f"from old_{other} import")
        if name == "host_engine":  # other FFI target names, or XLA would run the new ones
            call = "name, address = handler(kind, real)"
            if call not in text:
                raise ValueError(f"{rev}'s host_engine.py registers its targets in another "
                                 "way: rename them by hand to compare")
            text = text.replace(call, f"{call}\n    name = 'old_' + name")
        (folder / f"old_{name}.py").write_text(text)
    sys.path.insert(0, str(folder))
    return importlib.import_module("old_host_engine")


def timed(fn, args, reps: int) -> float:
    t = time.perf_counter()
    for _ in range(reps):
        out = fn(*args)
    jax.block_until_ready(out)
    return (time.perf_counter() - t) / reps * 1e3


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", required=True, help="the commit to compare against")
    p.add_argument("--circuit", choices=sorted(CIRCUITS), default="C5Q")
    p.add_argument("--seeds", type=int, default=3, help="problems vmapped together")
    p.add_argument("--batch", type=int, nargs="+", default=[32, 4, 1])
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--calls", type=int, default=100, help="calls per timed repeat")
    args = p.parse_args(argv)
    circuit = build_circuit(*CIRCUITS[args.circuit])
    with tempfile.TemporaryDirectory() as tmp:
        try:
            old = old_engine(args.rev, Path(tmp))
        except subprocess.CalledProcessError as e:
            print(f"error: cannot read the host engine at {args.rev!r}: {e.stderr.strip()}",
                  file=sys.stderr)
            raise SystemExit(2) from None
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        engines = {"old": old.host_readouts(circuit, jnp.complex64),
                   "new": host_engine.host_readouts(circuit, jnp.complex64)}
        for batch in args.batch:
            k = jax.random.split(jax.random.key(0), 3)
            x = jax.random.uniform(k[0], (args.seeds, batch, circuit.n_inputs), minval=-3,
                                   maxval=3)
            w = jax.random.uniform(k[1], (args.seeds, circuit.n_weights), minval=-1, maxval=1)
            ct = jax.random.normal(k[2], (args.seeds, batch, circuit.n_readouts))
            fns = {}
            for tag, f in engines.items():
                loss = lambda x, w, ct, f=f: (f(x, w) * ct).sum()  # noqa: E731
                fns[f"{tag}_forward"] = (jax.jit(jax.vmap(f)), (x, w))
                fns[f"{tag}_gradient"] = (jax.jit(jax.vmap(jax.grad(loss, argnums=(0, 1)))),
                                          (x, w, ct))
            outs = {name: jax.block_until_ready(fn(*a)) for name, (fn, a) in fns.items()}
            diff = max(float(jnp.abs(a - b).max()) for a, b in zip(
                jax.tree.leaves((outs["old_forward"], outs["old_gradient"])),
                jax.tree.leaves((outs["new_forward"], outs["new_gradient"])), strict=True))
            times: dict[str, list[float]] = {name: [] for name in fns}
            for _ in range(args.repeats):
                for name, (fn, a) in fns.items():
                    times[name].append(timed(fn, a, args.calls))
            row = {"circuit": circuit.name, "rev": args.rev, "seeds": args.seeds,
                   "batch": batch, "max_abs_diff": diff, "machine": machine()}
            for name, v in times.items():
                v = sorted(v)
                row[f"{name}_ms"] = {"best": round(v[0], 4), "median": round(v[len(v) // 2], 4)}
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()

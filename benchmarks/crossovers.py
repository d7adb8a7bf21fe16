"""Every exact engine at every qubit count, forward and adjoint gradient, at the batch sizes
the training loops use: where each engine is the fastest (the rows of `registry.choose`).

    python -m benchmarks.crossovers --qubits 4 5 6 7 8 9 10 11 12 13 14 15 16 \\
        --seeds 1 5 25 --out runs/crossovers.jsonl      # restartable: done rows are kept
    python -m benchmarks.crossovers --table runs/crossovers.jsonl   # the Markdown table

Each row times one DQN minibatch (--batch samples, 32) of the paper circuit with --actions
readouts for --seeds vmapped seeds, each seed with its own weights, as the training loops
call it (`jax.vmap` over seeds of the engine's batched function): compile, then the median
of --repeats calls of the forward and of the gradient (of the readouts' sum w.r.t. every
input and weight; `benchmarks.simulator.time_forward_and_grad`). Rows are
appended to --out as they finish, engine by engine in alternating order per size, so one
sitting measures every engine under the same load; a rerun skips the rows already there.
An engine whose gradient took longer than --give-up-s at some size is not run at larger
sizes of that batch (its row says so); `heisenberg` is not run above --unitary-qubits (its
2^n x 2^n unitary: 4^n x 8 bytes per matrix). The table marks the fastest engine per size
and what `auto` picks there now.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable
from pathlib import Path

from benchmarks import gpu
from benchmarks._help import parser

ARCH = "paper"
DIFF = "adjoint"


def engines_for(n_qubits: int, unitary_qubits: int) -> list[str]:
    """The exact engines with the adjoint on the CPU that may simulate `n_qubits` of the
    paper circuit (registry rows), heisenberg only up to `unitary_qubits`."""
    from qrl.quantum import build_circuit
    from qrl.quantum.engines.heisenberg import suffix_start
    from qrl.quantum.engines.registry import ENGINES

    circuit = build_circuit(ARCH, n_qubits, 4, "Q")
    out = []
    for name, spec in ENGINES.items():
        if spec.shots or DIFF not in spec.diffs or "cpu" not in spec.backends:
            continue
        if not spec.min_qubits <= n_qubits <= spec.max_qubits:
            continue
        if spec.needs_suffix and (suffix_start(circuit) is None or n_qubits > unitary_qubits):
            continue
        out.append(name)
    return out


def auto_engine(n_qubits: int, actions: int) -> str:
    """What `auto` runs for the paper circuit at this size on the CPU with the adjoint."""
    from qrl.quantum import build_circuit
    from qrl.quantum.engines.registry import choose

    return choose(build_circuit(ARCH, n_qubits, actions, "Q"), "cpu", DIFF)


def read_rows(path: Path) -> list[dict]:
    """The crossover rows of a JSON-lines file (a torn last line, from a stopped run, and
    lines that are not rows are dropped)."""
    return [r for r in gpu.read_rows(path)
            if isinstance(r, dict) and {"qubits", "seeds", "method"} <= set(r)]


def _key(row: dict) -> tuple[int, int, str]:
    return int(row["qubits"]), int(row["seeds"]), str(row["method"])


def bench_seeds(n_qubits: int, seeds: int, batch: int, actions: int, repeats: int,
                method: str) -> dict:
    """One row: `method` on `seeds` vmapped seeds x `batch` samples (own weights each)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks.simulator import compiled, machine, time_forward_and_grad
    from qrl.quantum import build_circuit
    from qrl.quantum.engines.options import BLOCK_QUBITS

    circuit = build_circuit(ARCH, n_qubits, actions, "Q")
    run = compiled(circuit, DIFF, True, method, BLOCK_QUBITS)
    rng = np.random.default_rng(0)
    inputs = jnp.asarray(rng.uniform(-np.pi, np.pi, (seeds, batch, circuit.n_inputs)),
                         jnp.float32)
    weights = jnp.asarray(rng.uniform(0, 2 * np.pi, (seeds, circuit.n_weights)), jnp.float32)
    return {"qubits": n_qubits, "seeds": seeds, "batch": batch, "method": method,
            "diff": DIFF, "arch": ARCH, "readouts": actions, "gates": circuit.gate_count(),
            **time_forward_and_grad(jax.vmap(run), inputs, weights, repeats),
            "machine": machine()}


def measure(qubits: Iterable[int], seed_counts: Iterable[int], out: Path, batch: int,
            actions: int, repeats: int, give_up_s: float, unitary_qubits: int,
            only: Iterable[str] | None = None) -> None:
    """Append a row per (qubits, seeds, engine) not yet in `out` (engines in `only` where
    given)."""
    done = {_key(r): r for r in read_rows(out)}
    for seeds in seed_counts:
        slow: set[str] = {m for (_, s, m), r in done.items()
                          if s == seeds and r.get("grad_s", 0) > give_up_s}
        for i, n in enumerate(sorted(qubits)):
            names = [m for m in engines_for(n, unitary_qubits) if only is None or m in only]
            order = names if i % 2 == 0 else names[::-1]  # alternate who goes first
            for method in order:
                if (n, seeds, method) in done:
                    continue
                if method in slow:
                    row = {"qubits": n, "seeds": seeds, "batch": batch, "method": method,
                           "diff": DIFF,
                           "skipped": f"gradient over {give_up_s:g} s at a smaller size"}
                else:
                    row = bench_seeds(n, seeds, batch, actions, repeats, method)
                    if row["grad_s"] > give_up_s:
                        slow.add(method)
                with out.open("a") as f:
                    f.write(json.dumps(row) + "\n")
                done[(n, seeds, method)] = row
                print(json.dumps(row), flush=True)


def _ms(x: float | None) -> str:
    return "-" if x is None else f"{1e3 * x:.2f}" if x < 0.1 else f"{1e3 * x:.0f}"


def table(rows: list[dict], actions: int = 4) -> str:
    """Per seed count and qubit count: each engine's forward and gradient ms, the fastest
    in bold, and `auto`'s pick now (Markdown)."""
    timed = [r for r in rows if "grad_s" in r]
    methods = sorted({r["method"] for r in rows})
    lines = ["| seeds x batch | qubits | " + " | ".join(f"{m} fwd / grad (ms)" for m in methods)
             + " | fastest fwd / grad | auto now |",
             "|---:|---:|" + "---|" * len(methods) + "---|---|"]
    for seeds in sorted({r["seeds"] for r in rows}):
        for n in sorted({r["qubits"] for r in rows if r["seeds"] == seeds}):
            here = {r["method"]: r for r in timed if r["seeds"] == seeds and r["qubits"] == n}
            if not here:
                continue
            fwd = min(here, key=lambda m: here[m]["forward_s"])
            grad = min(here, key=lambda m: here[m]["grad_s"])
            cells = []
            for m in methods:
                r = here.get(m)
                if r is None:
                    cells.append("-")
                    continue
                f, g = _ms(r["forward_s"]), _ms(r["grad_s"])
                cells.append(f"{f'**{f}**' if m == fwd else f} / {f'**{g}**' if m == grad else g}")
            batch = next(iter(here.values()))["batch"]
            lines.append(f"| {seeds} x {batch} | {n} | " + " | ".join(cells)
                         + f" | {fwd} / {grad} | {auto_engine(n, actions)} |")
    machines = sorted({r["machine"] for r in timed if "machine" in r})
    return "\n".join(lines) + ("\n\n" + "; ".join(machines) if machines else "")


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--qubits", type=int, nargs="+", default=list(range(4, 17)))
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 5, 25],
                   help="vmapped seeds (each its own weights), one table block each")
    p.add_argument("--batch", type=int, default=32, help="samples per seed (a minibatch)")
    p.add_argument("--actions", type=int, default=4)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--give-up-s", type=float, default=20.0,
                   help="an engine whose gradient took longer is not run at larger sizes")
    p.add_argument("--unitary-qubits", type=int, default=11,
                   help="heisenberg's largest size (its unitary is 4^n x 8 bytes)")
    p.add_argument("--engines", nargs="+", default=None,
                   help="measure only these engines (default: every exact adjoint engine)")
    p.add_argument("--out", type=Path, default=Path("runs/crossovers.jsonl"))
    p.add_argument("--table", type=Path, default=None,
                   help="print the Markdown table of this JSON-lines file and stop")
    args = p.parse_args(argv)
    if args.table is not None:
        if not args.table.is_file():
            print(f"error: no file {args.table}; give the --out file of a measuring run",
                  file=sys.stderr)
            return 2
        print(table(read_rows(args.table), args.actions))
        return 0
    if min(*args.qubits, *args.seeds, args.batch) < 1:
        print("error: --qubits, --seeds and --batch take positive integers", file=sys.stderr)
        return 2
    if args.engines is not None:
        from qrl.quantum.engines.registry import ENGINE_NAMES

        unknown = sorted(set(args.engines) - set(ENGINE_NAMES))
        if unknown:
            print(f"error: unknown engine {', '.join(unknown)}; choose from "
                  f"{', '.join(ENGINE_NAMES)}", file=sys.stderr)
            return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    measure(args.qubits, args.seeds, args.out, args.batch, args.actions, args.repeats,
            args.give_up_s, args.unitary_qubits, args.engines)
    print(table(read_rows(args.out), args.actions))
    return 0


if __name__ == "__main__":
    sys.exit(main())

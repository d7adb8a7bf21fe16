"""qrl against TensorFlow Quantum and PennyLane on the same workload, as one table.

    python -m benchmarks.run_all --qubits 5 10 15 --batch 32
    python -m benchmarks.run_all --peers tfq --rounds 5 --out runs/vs-tfq.jsonl
    python -m benchmarks.run_all --table runs/vs-tfq.jsonl   # the rounds' table again

With --rounds K, qrl and the peers take turns K times (who goes first alternates; qrl is
compiled afresh each round) and the table gives, per size and peer, the median over rounds
of the peer's time over qrl's in the same round, with the smallest and largest: one sitting's
drift shows as the spread instead of hiding in a single ratio.

Creates the peers' virtual environments on first use (benchmarks/peers/.venv-tfq with
tensorflow-quantum 0.7.6 and tensorflow 2.18; benchmarks/peers/.venv-pl with PennyLane and
JAX), exports the workload (benchmarks.workload), runs qrl in this process and each peer in
a child process on the same machine, each peer checking its readouts against qrl's first.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

from benchmarks._help import parser
from benchmarks.gpu import read_rows
from benchmarks.simulator import bench
from benchmarks.workload import workload

PEERS = Path(__file__).parent / "peers"
VENVS = {
    "tfq": (".venv-tfq", ["tensorflow-quantum==0.7.6", "tensorflow==2.18.*"], "tfq_bench.py"),
    "pennylane": (".venv-pl", ["pennylane", "pennylane-lightning", "jax[cpu]"],
                  "pennylane_bench.py"),
}


def venv_python(name: str) -> Path:
    """The peer's interpreter, creating and filling its venv on first use."""
    folder, packages, _ = VENVS[name]
    python = PEERS / folder / "bin" / "python"
    stamp = PEERS / folder / ".installed"
    if not stamp.exists():
        subprocess.run([sys.executable, "-m", "venv", str(PEERS / folder)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", *packages], check=True)
        stamp.touch()
    return python


def run_peer(name: str, works: list[Path], extra: list[str]) -> list[dict]:
    """The peer's JSON rows (an error row if it fails)."""
    try:
        python = venv_python(name)
    except subprocess.CalledProcessError as err:
        return [{"peer": name, "error": f"install failed: {err}"}]
    cmd = [str(python), str(PEERS / VENVS[name][2]), *map(str, works), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode:
        rows.append({"peer": name, "error": proc.stderr.strip().splitlines()[-1:]})
    return rows


def table(qrl_rows: list[dict], peer_rows: list[dict]) -> str:
    """Per qubit count and method: forward, gradient, compile, and qrl's speed-up on each."""
    lines = [f"{'qubits':>6} {'method':<30} {'forward':>10} {'gradient':>10} {'compile':>8} "
             f"{'qrl fwd x':>9} {'qrl grad x':>10}"]
    for n in sorted({r["qubits"] for r in qrl_rows}):
        mine = next(r for r in qrl_rows if r["qubits"] == n)
        rows = [("qrl " + mine["method"], mine)] + [
            (r["peer"], r) for r in peer_rows if r.get("qubits") == n and "error" not in r]
        for label, r in rows:
            fx = r["forward_s"] / mine["forward_s"]
            gx = r["grad_s"] / mine["grad_s"]
            lines.append(f"{n:>6} {label:<30} {r['forward_s'] * 1e3:>8.1f}ms "
                         f"{r['grad_s'] * 1e3:>8.1f}ms {r['compile_s']:>7.1f}s "
                         f"{fx:>8.1f}x {gx:>9.1f}x")
    errors = [r for r in peer_rows if "error" in r]
    lines += [f"error: {r['peer']}: {r['error']}" for r in errors]
    return "\n".join(lines)


def rounds_table(rows: list[dict]) -> str:
    """Per qubit count and peer: the median [min, max] over rounds of the peer's forward and
    gradient time over qrl's in the same round (Markdown)."""
    qrl = {(r["round"], r["qubits"]): r for r in rows if "method" in r and "round" in r}
    peers = [r for r in rows if "peer" in r and "error" not in r and "round" in r]
    lines = ["| qubits | peer | rounds | qrl fwd / grad (ms, median) | peer fwd / grad (ms, "
             "median) | qrl faster, forward | qrl faster, gradient |",
             "|---:|---|---:|---|---|---|---|"]
    for n in sorted({q for _, q in qrl}):
        for name in sorted({r["peer"] for r in peers if r["qubits"] == n}):
            pairs = [(r, qrl[r["round"], n]) for r in peers
                     if r["peer"] == name and r["qubits"] == n and (r["round"], n) in qrl]
            if not pairs:
                continue
            keys = ("forward_s", "grad_s")
            ratios = [sorted(p[key] / m[key] for p, m in pairs) for key in keys]
            mine = [statistics.median(m[key] for _, m in pairs) * 1e3 for key in keys]
            theirs = [statistics.median(p[key] for p, _ in pairs) * 1e3 for key in keys]
            lines.append(f"| {n} | {name} | {len(pairs)} | {mine[0]:.1f} / {mine[1]:.1f} | "
                         f"{theirs[0]:.1f} / {theirs[1]:.1f} | " + " | ".join(
                             f"{statistics.median(x):.1f}x [{x[0]:.1f}, {x[-1]:.1f}]"
                             for x in ratios) + " |")
    machines = sorted({r["machine"] for r in qrl.values() if "machine" in r})
    methods = sorted({r["method"] for r in qrl.values()})
    return "\n".join(lines) + f"\n\nqrl engine {', '.join(methods)}; " + "; ".join(machines)


def _peer_flags(name: str, repeats: int, args) -> list[str]:
    """A peer script's flags: its repeats, and PennyLane's lightning device alone unless
    --pl-default-qubit."""
    flags = ["--repeats", str(repeats)]
    if name == "pennylane" and not args.pl_default_qubit:
        flags += ["--devices", "lightning"]
    return flags


def _rounds(args, works: list[Path]) -> list[dict]:
    """K rounds of qrl and each peer, the first to go alternating; rows appended to --out."""
    rows = []
    for k in range(args.rounds):
        sides = ["qrl", *args.peers]
        for side in sides if k % 2 == 0 else sides[::-1]:
            if side == "qrl":
                new = [bench(n, "adjoint", args.batch, 4, args.repeats, "paper")
                       for n in args.qubits]
            else:
                new = run_peer(side, works, _peer_flags(side, args.repeats, args))
            for row in new:
                row["round"] = k
                print(json.dumps(row), flush=True)
                if args.out is not None:
                    with args.out.open("a") as f:
                        f.write(json.dumps(row) + "\n")
            rows += new
    return rows


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--qubits", type=int, nargs="+", default=[5, 10, 15])
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--peers", nargs="*", default=list(VENVS), choices=list(VENVS))
    p.add_argument("--work", type=Path, default=PEERS / "work")
    p.add_argument("--pl-default-qubit", action="store_true",
                   help="also time PennyLane default.qubit (JAX); its jit can take many minutes")
    p.add_argument("--rounds", type=int, default=1,
                   help="K > 1: qrl and the peers take turns K times; median ratios [range]")
    p.add_argument("--out", type=Path, default=None,
                   help="append the rounds' JSON rows here (with --rounds)")
    p.add_argument("--table", type=Path, default=None,
                   help="print the rounds' table of this --out file and stop")
    args = p.parse_args(argv)
    if args.table is not None:
        if not args.table.is_file():
            print(f"error: no file {args.table}; give the --out file of a --rounds run",
                  file=sys.stderr)
            sys.exit(2)
        print(rounds_table(read_rows(args.table)))
        return
    if args.rounds < 1:
        print("error: --rounds takes a positive integer", file=sys.stderr)
        sys.exit(2)
    args.work.mkdir(parents=True, exist_ok=True)
    works, qrl_rows = [], []
    for n in args.qubits:
        path = args.work / f"{n}q.json"
        path.write_text(json.dumps(workload(n, args.batch)))
        works.append(path)
    if args.rounds > 1:
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
        print(rounds_table(_rounds(args, works)))
        return
    for n in args.qubits:
        row = bench(n, "adjoint", args.batch, 4, args.repeats, "paper")
        print(json.dumps(row), flush=True)
        qrl_rows.append(row)
    peer_rows = []
    for name in args.peers:
        for row in run_peer(name, works, _peer_flags(name, max(2, args.repeats // 2), args)):
            print(json.dumps(row), flush=True)
            peer_rows.append(row)
    print(table(qrl_rows, peer_rows))


if __name__ == "__main__":
    main()

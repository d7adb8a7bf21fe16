"""qrl against TensorFlow Quantum and PennyLane on the same workload, as one table.

    python -m benchmarks.run_all --qubits 5 10 15 --batch 32

Creates the peers' virtual environments on first use (benchmarks/peers/.venv-tfq with
tensorflow-quantum 0.7.6 and tensorflow 2.18; benchmarks/peers/.venv-pl with PennyLane and
JAX), exports the workload (benchmarks.workload), runs qrl in this process and each peer in
a child process on the same machine, each peer checking its readouts against qrl's first.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from benchmarks._help import parser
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


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--qubits", type=int, nargs="+", default=[5, 10, 15])
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--peers", nargs="*", default=list(VENVS), choices=list(VENVS))
    p.add_argument("--work", type=Path, default=PEERS / "work")
    p.add_argument("--pl-default-qubit", action="store_true",
                   help="also time PennyLane default.qubit (JAX); its jit can take many minutes")
    args = p.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    works, qrl_rows = [], []
    for n in args.qubits:
        path = args.work / f"{n}q.json"
        path.write_text(json.dumps(workload(n, args.batch)))
        works.append(path)
        row = bench(n, "adjoint", args.batch, 4, args.repeats, "paper")
        print(json.dumps(row), flush=True)
        qrl_rows.append(row)
    peer_rows = []
    for name in args.peers:
        extra = ["--repeats", str(max(2, args.repeats // 2))]
        if name == "pennylane" and not args.pl_default_qubit:
            extra += ["--devices", "lightning"]
        for row in run_peer(name, works, extra):
            print(json.dumps(row), flush=True)
            peer_rows.append(row)
    print(table(qrl_rows, peer_rows))


if __name__ == "__main__":
    main()

"""qrl's `pqc` against CleanQRL's own `dqn_quantum.py`, same model, config and seeds, side by side.

    python -m benchmarks.cleanqrl_dqn --cleanqrl PATH --steps 5000 --seeds 0 1 --out runs/cleanqrl

PATH is a checkout of georgkruse/cleanqrl (the peer runs from it, unmodified). Its venv,
benchmarks/peers/.venv-cleanqrl, is made on first use only, never by `make test`, with the
pip pins of its environment.yaml (`peer_pins`; torch is this machine's CPU build in place of
the file's CUDA 2.6.0, and Python is this machine's 3.11 in place of its 3.12). The model is
SPEC 9's circuit at 4 qubits x 5 layers (62 parameters) and the config CleanQRL's benchmark
file configs/benchmarks/dqn_quantum_cartpole.yaml with `total_timesteps` = --steps: each seed
of the peer runs in its own process, one torch thread, one after the other; qrl runs
`experiments.cartpole --variant pqc --layers 5 --protocol cleanqrl` with all seeds vmapped in
one process. One JSON line per side: process wall, steps/s (the peer's also after learning
starts; qrl's also per seed once compiled, the driver's rate of each chunk after the first)
and per-seed episode returns against steps; OUT/rows.jsonl keeps them and OUT/curves.png
draws both sides' learning curves (100-episode trailing means).
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks._help import parser
from benchmarks.side_by_side import plot_curves, run_peer_script, run_qrl_cartpole, venv_python

PEERS = Path(__file__).parent / "peers"
PEER_VENV = PEERS / ".venv-cleanqrl"
# environment.yaml pins CUDA torch 2.6.0 (and its nvidia-*/triton wheels) on Python 3.12; here
# torch is the machine's CPU build (with the sympy it needs), the rest are the file's own pins.
CUDA_ONLY = ("nvidia-", "triton", "torch==", "sympy==", "mpmath==")  # torch 2.13 needs newer sympy
TORCH = "torch==2.13.0"
QRL_FLAGS = ("--variant", "pqc", "--layers", "5", "--protocol", "cleanqrl")


def peer_pins(cleanqrl: Path) -> list[str]:
    """The pip pins of the checkout's environment.yaml, CUDA wheels swapped for CPU torch."""
    pins, in_pip = [], False
    for line in (cleanqrl / "environment.yaml").read_text().splitlines():
        item = line.strip().removeprefix("- ").strip()
        if item == "pip:":
            in_pip = True
        elif in_pip and "==" in item and not item.startswith(CUDA_ONLY):
            pins.append(item)
    return [*pins, TORCH]


def peer_python(cleanqrl: Path) -> Path:
    """The peer's interpreter, creating and filling its venv on first use."""
    return venv_python(PEER_VENV, peer_pins(cleanqrl))


def run_peer(cleanqrl: Path, out: Path, steps: int, seed: int, device: str | None,
             python: Path, script: str = "cleanqrl_dqn_peer.py") -> dict:
    """One seed of a CleanQRL script (through its peer wrapper in benchmarks/peers/): its
    JSON row (an error row if it fails)."""
    cmd = [str(python), str(PEERS / script), str(cleanqrl), str(out / f"cleanqrl-seed{seed}"),
           "--steps", str(steps), "--seed", str(seed)]
    if device:
        cmd += ["--device", device]
    return run_peer_script(cmd, "cleanqrl", seed=seed)


def run_qrl(out: Path, steps: int, seeds: list[int]) -> dict:
    """qrl's pqc under CleanQRL's protocol, the seeds vmapped in one process."""
    run = run_qrl_cartpole(out / "qrl", QRL_FLAGS, seeds, steps)
    if "error" in run:
        return {"peer": "qrl", "error": run["error"]}
    wall, metrics = run["wall_s"], run["metrics"]
    train_wall = float(run["results"].get("wall_s") or wall)
    # the driver's per-seed rate of each jitted chunk after the first (which compiles)
    chunk = int(json.loads((out / "qrl" / "config.json").read_text()).get("chunk_steps", 1000))
    rates = sorted({float(r["fps"]) for recs in metrics.values() for r in recs
                    if isinstance(r.get("fps"), int | float) and r.get("frames", 0) > chunk})
    return {"peer": "qrl", "seeds": seeds, "steps": steps, "wall_s": round(wall, 2),
            "train_wall_s": round(train_wall, 2),
            "steps_per_s": round(len(seeds) * steps / wall, 2),
            "steps_per_s_per_seed": round(steps / wall, 2),
            "compiled_steps_per_s_per_seed": rates[len(rates) // 2] if rates else None,
            "episodes": run["episodes"]}


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--cleanqrl", type=Path, required=True, help="a georgkruse/cleanqrl checkout")
    p.add_argument("--steps", type=int, default=5000, help="env steps per seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="consecutive seeds")
    p.add_argument("--device", default=None,
                   help="the peer's PennyLane device (left out: its config's, lightning.qubit)")
    p.add_argument("--peer-python", type=Path, default=None,
                   help="an interpreter that has the peer's packages (left out: "
                        "benchmarks/peers/.venv-cleanqrl, made on first use)")
    p.add_argument("--skip-peer", action="store_true", help="run qrl only")
    p.add_argument("--out", type=Path, default=Path("runs/cleanqrl-dqn"))
    args = p.parse_args(argv)
    if not (args.cleanqrl / "cleanqrl" / "dqn_quantum.py").is_file():
        raise SystemExit(f"{args.cleanqrl} is no cleanqrl checkout (no cleanqrl/dqn_quantum.py)")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [run_qrl(args.out, args.steps, args.seeds)]
    print(json.dumps({k: v for k, v in rows[-1].items() if k != "episodes"}), flush=True)
    if not args.skip_peer:
        python = args.peer_python or peer_python(args.cleanqrl)
        for seed in args.seeds:
            rows.append(run_peer(args.cleanqrl, args.out, args.steps, seed, args.device, python))
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "episodes"}),
                  flush=True)
    with open(args.out / "rows.jsonl", "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    plot_curves(rows, args.out / "curves.png",
                {"qrl": "qrl pqc", "cleanqrl": "CleanQRL dqn_quantum.py"},
                "CartPole-v1, SPEC 9 circuit 4 qubits x 5 layers, CleanQRL's config")
    print(f"wrote {args.out / 'rows.jsonl'} and {args.out / 'curves.png'}")


if __name__ == "__main__":
    main()

"""qrl's circuit PPO against CleanQRL's own `ppo_quantum.py`, same model, config and seeds.

    python -m benchmarks.cleanqrl_ppo --cleanqrl PATH --steps 3200 --seeds 0 1 --out runs/cq-ppo

PATH is a checkout of georgkruse/cleanqrl (the peer runs from it, unmodified, through
benchmarks/peers/cleanqrl_ppo_peer.py, in the venv that benchmarks.cleanqrl_dqn makes on
first use, never by `make test`). The model is SPEC 9's circuit at 4 qubits x 5 layers for
the actor (<Z_0>, <Z_1> times a trainable scale each) and for the critic (<Z_0> times one);
the config is CleanQRL's configs/benchmarks/ppo_quantum_cartpole.yaml with
`total_timesteps` = --steps: 5 envs x 128 steps, 4 epochs x 4 minibatches, Adam 1e-2 for
the input scales and weights and 0.1 for the output scales, all annealed, value clip 0.2,
entropy 0.01, the arctan observation. Each seed of the peer runs in its own process, one
torch thread, one after the other; qrl runs `experiments.cartpole --algo ppo --variant pqc
--layers 5 --envs 5 --lr 1e-2 --lr-output-scale 0.1` with the seeds vmapped in one process.
One JSON line per side (wall, env steps/s, episodes); OUT/rows.jsonl keeps them and
OUT/curves.png draws both sides' learning curves (100-episode trailing means).
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks._help import parser
from benchmarks.cleanqrl_dqn import peer_python, run_peer
from benchmarks.side_by_side import plot_curves, run_qrl_cartpole

QRL_FLAGS = ("--algo", "ppo", "--variant", "pqc", "--layers", "5", "--envs", "5",
             "--lr", "1e-2", "--lr-output-scale", "0.1")  # the yaml's values (qrl's defaults
# already are its 128 steps, 4 x 4, GAE 0.95, clips 0.2, entropy 0.01, value 0.5, norm 0.5)


def run_qrl(out: Path, steps: int, seeds: list[int]) -> dict:
    """qrl's pqc PPO under CleanQRL's config, the seeds vmapped in one process."""
    run = run_qrl_cartpole(out / "qrl", QRL_FLAGS, seeds, steps)
    if "error" in run:
        return {"peer": "qrl", "error": run["error"]}
    wall = run["wall_s"]
    return {"peer": "qrl", "seeds": seeds, "steps": steps, "wall_s": round(wall, 2),
            "train_wall_s": run["results"].get("wall_s"),
            "steps_per_s": round(len(seeds) * steps / wall, 2),
            "steps_per_s_per_seed": round(steps / wall, 2), "episodes": run["episodes"]}


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--cleanqrl", type=Path, required=True, help="a georgkruse/cleanqrl checkout")
    p.add_argument("--steps", type=int, default=3200, help="env steps per seed (all envs)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="consecutive seeds")
    p.add_argument("--device", default=None,
                   help="the peer's PennyLane device (left out: its config's, lightning.qubit)")
    p.add_argument("--peer-python", type=Path, default=None,
                   help="an interpreter that has the peer's packages (left out: "
                        "benchmarks/peers/.venv-cleanqrl, made on first use)")
    p.add_argument("--skip-peer", action="store_true", help="run qrl only")
    p.add_argument("--out", type=Path, default=Path("runs/cleanqrl-ppo"))
    args = p.parse_args(argv)
    if not (args.cleanqrl / "cleanqrl" / "ppo_quantum.py").is_file():
        raise SystemExit(f"{args.cleanqrl} is no cleanqrl checkout (no cleanqrl/ppo_quantum.py)")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [run_qrl(args.out, args.steps, args.seeds)]
    print(json.dumps({k: v for k, v in rows[-1].items() if k != "episodes"}), flush=True)
    if not args.skip_peer:
        python = args.peer_python or peer_python(args.cleanqrl)
        for seed in args.seeds:
            rows.append(run_peer(args.cleanqrl, args.out, args.steps, seed, args.device, python,
                                 script="cleanqrl_ppo_peer.py"))
            print(json.dumps({k: v for k, v in rows[-1].items() if k != "episodes"}),
                  flush=True)
    with open(args.out / "rows.jsonl", "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    plot_curves(rows, args.out / "curves.png",
                {"qrl": "qrl pqc PPO", "cleanqrl": "CleanQRL ppo_quantum.py"},
                "CartPole-v1 PPO, SPEC 9 circuits 4 qubits x 5 layers, CleanQRL's config")
    print(f"wrote {args.out / 'rows.jsonl'} and {args.out / 'curves.png'}")


if __name__ == "__main__":
    main()

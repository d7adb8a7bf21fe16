"""qrl's classical PPO against PureJaxRL's own `ppo.py`, same config and seeds, side by side.

    python -m benchmarks.purejaxrl_ppo --purejaxrl PATH --seeds 0 1 2 3 4 5 6 7 --out runs/pjr

PATH is a checkout of luchris429/purejaxrl (the peer runs from it, unmodified, through
benchmarks/peers/purejaxrl_ppo_peer.py). Its venv, benchmarks/peers/.venv-purejaxrl, is made
on first use only, never by `make test`: this machine's jax version and the peer's imports
(flax, optax, distrax, gymnax 0.0.9 (the last whose `step` returns the five values ppo.py
unpacks), six). Both sides run
PureJaxRL's CartPole-v1 config (500k env steps, 4 envs x 128 steps, 4 epochs x 4
minibatches, rate 2.5e-4 annealed, ...: qrl's `--algo ppo` defaults) with the seeds vmapped
in one process. What differs by design: the network (PureJaxRL's is tanh 64-64 with
orthogonal init, qrl's `mlp` relu 64-64 with flax's default init) and the 500-step
truncation (PureJaxRL's is a terminal, qrl bootstraps from the last observation).
Scored on the 100-episode trailing mean of training returns: per seed the first env step at
which it reaches 195 and 475, and Meyer et al.'s sample complexity over seeds (delta 0.5 and
0.9, bootstrap intervals). One JSON line per side; OUT/rows.jsonl keeps them with the
episodes, OUT/curves.png draws both sides' curves.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks._help import parser
from benchmarks.side_by_side import (
    curve,
    plot_curves,
    run_peer_script,
    run_qrl_cartpole,
    venv_python,
)

PEERS = Path(__file__).parent / "peers"
PEER_VENV = PEERS / ".venv-purejaxrl"
THRESHOLDS = (195.0, 475.0)
DELTAS = (0.5, 0.9)


def peer_pins() -> list[str]:
    """The peer's packages: this machine's jax (one sitting, one XLA) and ppo.py's imports."""
    import jax

    # gymnax 0.0.9: the last whose step returns the 5 values ppo.py unpacks (1.x: 6)
    return [f"jax=={jax.__version__}", "flax", "optax", "distrax", "gymnax==0.0.9", "six"]


def peer_python() -> Path:
    """The peer's interpreter, creating and filling its venv on first use."""
    return venv_python(PEER_VENV, peer_pins())


def run_peer(purejaxrl: Path, steps: int, seeds: list[int], python: Path) -> dict:
    """PureJaxRL's ppo.py, its seeds vmapped in one process: its JSON row."""
    return run_peer_script([str(python), str(PEERS / "purejaxrl_ppo_peer.py"), str(purejaxrl),
                            "--steps", str(steps), "--seeds", *map(str, seeds)], "purejaxrl")


def run_qrl(out: Path, steps: int, seeds: list[int]) -> dict:
    """qrl's `--algo ppo --variant mlp` (PureJaxRL's config), the seeds vmapped in one process."""
    run = run_qrl_cartpole(out / "qrl", ("--algo", "ppo", "--variant", "mlp"), seeds, steps)
    if "error" in run:
        return {"peer": "qrl", "error": run["error"]}
    return {"peer": "qrl", "seeds": seeds, "steps": steps,
            "process_wall_s": round(run["wall_s"], 2), "wall_s": run["results"].get("wall_s"),
            "steps_per_s": round(len(seeds) * steps / run["wall_s"], 1),
            "episodes": run["episodes"]}


def score(row: dict) -> dict:
    """Per-seed first reach of each threshold and the sample complexity over the seeds."""
    from qrl.analysis.sample_complexity import estimate, first_reach

    out = {}
    for threshold in THRESHOLDS:
        reach = np.asarray([first_reach(*curve(eps), threshold)
                            for eps in row["episodes"].values()])
        out[f"reach_{threshold:g}"] = [None if np.isinf(r) else int(r) for r in reach]
        for delta in DELTAS:
            s = estimate(reach, delta)
            out[f"sc_{threshold:g}_{delta:g}"] = [
                None if np.isinf(x) else round(x) for x in (s.estimate, s.low, s.high)]
    return out


CURVE_POINTS = 40  # per seed in the compact data


def compact(rows: list[dict], argv: list[str]) -> dict:
    """What the page needs, small: per side its walls, rates, scores and each seed's curve
    (the 100-episode trailing mean) at CURVE_POINTS steps; plus command, commit, machine."""
    from qrl.analysis.results_pages import machine
    from qrl.train.provenance import git_commit

    sides = []
    for row in rows:
        side = {k: v for k, v in row.items() if k != "episodes"}
        if "error" not in row:
            side["curves"] = {}
            for seed, eps in row["episodes"].items():
                steps, means = curve(eps)
                pick = np.unique(np.linspace(0, len(steps) - 1, CURVE_POINTS).astype(int))
                side["curves"][seed] = [[int(steps[i]), None if np.isnan(means[i])
                                         else round(float(means[i]), 1)] for i in pick]
        sides.append(side)
    return {"command": " ".join(["python -m benchmarks.purejaxrl_ppo", *argv]),
            "commit": git_commit(), "machine": machine(),
            "date": time.strftime("%Y-%m-%d", time.gmtime()), "sides": sides}


def _k(x: float | None) -> str:
    return "never" if x is None else f"{x / 1000:.0f}k"


def table(data: dict) -> str:
    """The page's Markdown table from the compact data."""
    names = {"qrl": "qrl `--algo ppo --variant mlp`", "purejaxrl": "PureJaxRL `ppo.py`"}
    lines = [f"{data['date']}, commit {data['commit']}, {data['machine']}: `{data['command']}`"
             " (one sitting, one side after the other; a study run had one of the two cores).", "",
             "| side | seeds | process wall (s) | env steps/s, all seeds | 195: reached | "
             "195: 50% / 90% by [95% CI] | 475: reached | 475: 50% / 90% by [95% CI] |",
             "|---|---:|---:|---:|---|---|---|---|"]
    for side in data["sides"]:
        if "error" in side:
            lines.append(f"| {names[side['peer']]} | failed: {side['error'][-1]} |||||||")
            continue
        cells = []
        for t in ("195", "475"):
            reach = side[f"reach_{t}"]
            cells.append(f"{sum(r is not None for r in reach)} of {len(reach)}")
            cells.append(" / ".join(
                f"{_k(e)} [{_k(lo)}, {_k(hi)}]"
                for e, lo, hi in (side[f"sc_{t}_{d:g}"] for d in DELTAS)))
        wall = side["process_wall_s"]  # the whole process: start-up, compiles, training
        rate = len(side["seeds"]) * side["steps"] / wall
        lines.append(f"| {names[side['peer']]} | {len(side['seeds'])} | {wall:.0f} | "
                     f"{rate:,.0f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_page(data_path: Path, page: Path) -> None:
    """Rewrite the page's `purejaxrl` table from the compact data alone."""
    from qrl.analysis.results_pages import rewrite

    data = json.loads(data_path.read_text())
    page.write_text(rewrite(page.read_text(), "purejaxrl", table(data), kind="bench"))


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--purejaxrl", type=Path, required=True,
                   help="a luchris429/purejaxrl checkout")
    p.add_argument("--steps", type=int, default=500_000, help="env steps per seed")
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(8)),
                   help="consecutive seeds")
    p.add_argument("--peer-python", type=Path, default=None,
                   help="an interpreter that has the peer's packages (left out: "
                        "benchmarks/peers/.venv-purejaxrl, made on first use)")
    p.add_argument("--skip-peer", action="store_true", help="run qrl only")
    p.add_argument("--out", type=Path, default=Path("runs/purejaxrl-ppo"))
    p.add_argument("--data", type=Path, default=None,
                   help="also write the compact summary here (e.g. "
                        "docs/results/data/policies/purejaxrl-ppo.json)")
    p.add_argument("--page", type=Path, default=None,
                   help="rewrite this page's purejaxrl table from --data and stop (no run)")
    args = p.parse_args(argv)
    if args.page:
        if not args.data or not args.data.is_file():
            raise SystemExit("--page needs --data naming an existing summary")
        write_page(args.data, args.page)
        print(f"wrote {args.page}")
        return
    if not (args.purejaxrl / "purejaxrl" / "ppo.py").is_file():
        raise SystemExit(f"{args.purejaxrl} is no purejaxrl checkout (no purejaxrl/ppo.py)")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = [run_qrl(args.out, args.steps, args.seeds)]
    if not args.skip_peer:
        python = args.peer_python or peer_python()
        rows.append(run_peer(args.purejaxrl, args.steps, args.seeds, python))
    for row in rows:
        if "error" not in row:
            row.update(score(row))
        print(json.dumps({k: v for k, v in row.items() if k != "episodes"}), flush=True)
    with open(args.out / "rows.jsonl", "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    plot_curves(rows, args.out / "curves.png",
                {"qrl": "qrl --algo ppo mlp", "purejaxrl": "PureJaxRL ppo.py"},
                "CartPole-v1 PPO, PureJaxRL's config, one line per seed", THRESHOLDS)
    print(f"wrote {args.out / 'rows.jsonl'} and {args.out / 'curves.png'}")
    if args.data:
        args.data.parent.mkdir(parents=True, exist_ok=True)
        args.data.write_text(json.dumps(compact(rows, argv if argv is not None
                                                else sys.argv[1:])) + "\n")
        print(f"wrote {args.data}")


if __name__ == "__main__":
    main()

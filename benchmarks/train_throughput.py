"""Training frames per second of `experiments.atari` (Breakout), compile time excluded.

    python -m benchmarks.train_throughput --variants D5Q D10Q D15Q C10Q classical --seeds 1 5
    python -m benchmarks.train_throughput --variants nature D5D --seeds 1 --protocol dopamine \
        --buffer 750000
    python -m benchmarks.train_throughput --variants D10Q --engines blocks auto --rounds 3

For each (variant, seeds) this builds the real training run (host Atari loop, jitted and
seed-vmapped act / store / learn), runs a warm-up that compiles everything, then times
`--steps` agent steps with learning on (one update every 4 steps, batch 32) and prints one
JSON line: frames/s summed over seeds, per seed, and per CPU core, beside the paper's rate
(10M frames in 18 h / 40 h / 65 h on 8 cores at 5 / 10 / 15 qubits). With several --engines
(experiments.atari's --engine) and --rounds K, the engines take turns K times per (variant,
seeds), the first alternating: a side-by-side in one process.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

from benchmarks._help import parser
from benchmarks.simulator import machine

PAPER_FPS_PER_CORE = {5: 1e7 / (18 * 3600) / 8, 10: 1e7 / (40 * 3600) / 8,
                      15: 1e7 / (65 * 3600) / 8}


def measure(variant: str, seeds: int, steps: int, warmup: int, buffer: int = 5000,
            protocol: str = "paper", extra: tuple[str, ...] = ()) -> dict:
    """Frames/s of one configuration's training loop after compilation; `extra`: more
    `experiments.atari` flags (a later --game overrides Breakout)."""
    from experiments.atari import config_from_args, parser
    from qrl.train.host_loop import train_host
    from qrl.train.runner import prepare_out

    total = warmup + steps
    args = parser().parse_args(["--variant", variant, "--game", "breakout", "--seeds",
                                str(seeds), "--frames", str(4 * total), "--learning-starts",
                                "64", "--buffer", str(buffer), "--protocol", protocol,
                                "--eval-episodes", "1", "--eval-max-steps", "1",
                                "--no-tensorboard", *extra])
    # progress (what the timer reads) is reported once per chunk: 100-step chunks
    config = dataclasses.replace(config_from_args(args), chunk_steps=100)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        prepare_out(config, out, False)
        marks: dict[str, float] = {}
        import qrl.train.bookkeeping as bk

        advance = bk.RunBook.advance

        def timed_advance(self, frames):
            if frames >= 4 * warmup and "start" not in marks:
                marks["start"], marks["start_frames"] = time.perf_counter(), frames
            marks["end"], marks["end_frames"] = time.perf_counter(), frames
            return advance(self, frames)

        bk.RunBook.advance = timed_advance
        try:
            train_host(config, out)
        finally:
            bk.RunBook.advance = advance
    frames = (marks["end_frames"] - marks["start_frames"]) * seeds
    fps = frames / (marks["end"] - marks["start"])
    cores = os.cpu_count() or 1
    qubits = int("".join(c for c in variant if c.isdigit()) or 0)
    row = {"variant": variant, "seeds": seeds, "buffer": buffer, "protocol": protocol,
           "frames_per_s": round(fps, 1),
           "frames_per_s_per_seed": round(fps / seeds, 1),
           "frames_per_s_per_core": round(fps / cores, 2), "machine": machine()}
    if qubits in PAPER_FPS_PER_CORE:
        row["paper_frames_per_s_per_core"] = round(PAPER_FPS_PER_CORE[qubits], 2)
        row["ratio_to_paper_per_core"] = round(fps / cores / PAPER_FPS_PER_CORE[qubits], 1)
    return row


def main(argv: list[str] | None = None) -> None:
    p = parser(__doc__)
    p.add_argument("--variants", nargs="+", default=["D5Q", "D10Q", "D15Q", "C10Q", "classical"])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
    p.add_argument("--steps", type=int, default=400, help="timed agent steps")
    p.add_argument("--warmup", type=int, default=100, help="untimed agent steps (compile)")
    p.add_argument("--buffer", type=int, default=5000,
                   help="replay capacity (frames) per seed; sampling reads per-block counts "
                        "over all of it, so a run's own size (e.g. 750000) times what it pays")
    p.add_argument("--protocol", default="paper", help="experiments.atari's --protocol")
    p.add_argument("--engines", nargs="+", default=["auto"],
                   help="experiments.atari's --engine values to time side by side")
    p.add_argument("--rounds", type=int, default=1, help="turns per engine (with --engines)")
    args = p.parse_args(argv)
    for variant in args.variants:
        for seeds in args.seeds:
            for k in range(args.rounds):
                for engine in args.engines if k % 2 == 0 else args.engines[::-1]:
                    row = measure(variant, seeds, args.steps, args.warmup, args.buffer,
                                  args.protocol, ("--engine", engine))
                    print(json.dumps({**row, "engine": engine, "round": k}), flush=True)


if __name__ == "__main__":
    main()

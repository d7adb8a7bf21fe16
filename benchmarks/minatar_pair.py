"""Two MinAtar trainings side by side in one process, chunk by chunk interleaved.

`python -m benchmarks.minatar_pair [--a "--variant C5Q"] [--b "--variant minatar"] [--steps 60000]`

Each arm is the training loop `python -m experiments.minatar <flags>` runs (the same
config, `JaxStepper`, chunk and evaluation schedule, final evaluation), without its
bookkeeping (metrics files, checkpoints: the same for both arms). The arms alternate chunk
by chunk, the order swapped every round, so a machine whose speed drifts within minutes
(this project's 2-core VM: the same command 70-111 s within an hour) slows both alike and
their ratio holds where two sequential runs' does not. Per arm: building the stepper
(init compile), the first chunk (the chunk's compile and run), the other chunks, the first
evaluation (compile and run), the others, and the total; ratios a / b of the totals and of
the steady chunks. Prints one JSON line.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import time

from benchmarks._help import parser
from experiments.minatar import config_from_args
from experiments.minatar import parser as minatar_parser
from qrl.train.driver import eval_seed, frames_per_step, next_chunk, total_steps
from qrl.train.jax_loop import JaxStepper


def _arm(flags: str, steps: int) -> dict:
    args = minatar_parser().parse_args([*shlex.split(flags), "--steps", str(steps),
                                        "--no-tensorboard"])
    config = config_from_args(args)
    t = time.perf_counter()
    stepper = JaxStepper(config)
    return {"flags": flags, "config": config, "stepper": stepper,
            "init_s": time.perf_counter() - t, "chunks": [], "evals": []}


def _timed(fn, *args) -> float:
    t = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--a", default="--variant C5Q", help="experiments.minatar flags of arm a")
    p.add_argument("--b", default="--variant minatar", help="experiments.minatar flags of arm b")
    p.add_argument("--steps", type=int, default=60_000, help="env steps per seed")
    args = p.parse_args()
    arms = {"a": _arm(args.a, args.steps), "b": _arm(args.b, args.steps)}
    config = arms["a"]["config"]
    if (total_steps(config), config.chunk_steps, config.eval_every_frames) != (
            total_steps(arms["b"]["config"]), arms["b"]["config"].chunk_steps,
            arms["b"]["config"].eval_every_frames):
        raise SystemExit("the two arms need the same steps, chunk and evaluation schedule")
    fps, total, every = frames_per_step(config), total_steps(config), config.eval_every_frames
    step, next_eval, k = 0, every, 0
    while step < total:
        n = next_chunk(config, step, -(-next_eval // fps) if every else None, None)
        order = ("a", "b") if k % 2 == 0 else ("b", "a")
        for name in order:
            arms[name]["chunks"].append(_timed(arms[name]["stepper"].advance, step, n))
        step += n
        if every and step * fps >= next_eval:
            for name in order:
                st = arms[name]["stepper"]
                arms[name]["evals"].append(_timed(st.evaluate, eval_seed(config, step)))
            while next_eval <= step * fps:
                next_eval += every
        k += 1
    for name in ("a", "b"):
        st = arms[name]["stepper"]
        arms[name]["evals"].append(_timed(st.evaluate, eval_seed(config, total, final=True)))
    out = {"steps": args.steps, "seeds": config.seeds,
           "machine": f"{platform.machine()} x{os.cpu_count()}"}
    for name, arm in arms.items():
        c, e = arm["chunks"], arm["evals"]
        out[name] = {"flags": arm["flags"], "init_s": round(arm["init_s"], 2),
                     "first_chunk_s": round(c[0], 2), "other_chunks_s": round(sum(c[1:]), 2),
                     "first_eval_s": round(e[0], 2), "other_evals_s": round(sum(e[1:]), 2),
                     "total_s": round(arm["init_s"] + sum(c) + sum(e), 2)}
    out["ratio_total"] = round(out["a"]["total_s"] / out["b"]["total_s"], 3)
    out["ratio_other_chunks"] = round(out["a"]["other_chunks_s"] / out["b"]["other_chunks_s"], 3)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

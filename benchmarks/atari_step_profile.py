"""Where an Atari training step's time goes: the update, the action, the rest of the loop,
and the update's most expensive compiled ops (JAX profiler trace, summed per op).

    python -m benchmarks.atari_step_profile --variant nature --protocol dopamine --top 12

Builds the real host-loop stepper (Breakout, one seed, a 5,000-frame buffer), plays 200
agent steps to fill it, then prints JSON lines: the median update (`learn`) and action
(`act`) times, the wall time of 100 agent steps (25 updates) and what of it is outside the
updates, and the `--top` ops of the update by time (five profiled updates), each with the
JAX op it was compiled from.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from benchmarks.simulator import machine, median_time


def median_ms(fn, repeats: int) -> float:
    """Median ms of `fn()` (benchmarks.simulator.median_time's loop)."""
    return round(1e3 * median_time(fn, (), repeats), 2)


def top_ops(fn, repeats: int, top: int) -> list[tuple[str, float]]:
    """The `top` compiled ops of `fn` by time per call (ms), from a profiler trace."""
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            for _ in range(repeats):
                fn()
        trace = next(Path(tmp).rglob("*.trace.json.gz"))
        events = json.load(gzip.open(trace))["traceEvents"]
    total: collections.Counter = collections.Counter()
    for e in events:
        name = e.get("name", "")
        if e.get("ph") == "X" and not name.startswith(("$", "Thunk", "Pjit", "Common")):
            total[name] += e["dur"]
    return [(name, round(us / repeats / 1e3, 2)) for name, us in total.most_common(top)]


def op_names(compiled_text: str) -> dict[str, str]:
    """HLO instruction name -> the JAX op it came from (its metadata op_name), else its
    result shape."""
    names = {}
    for name, shape, rest in re.findall(r"^\s*(?:ROOT )?%(\S+) = (\S+) (.*)$", compiled_text,
                                        flags=re.M):
        op = re.search(r'metadata=\{op_name="([^"]+)"', rest)
        names[name] = op.group(1).split("/", 1)[-1] if op else shape
    return names


def main(argv: list[str] | None = None) -> None:
    from experiments.atari import config_from_args, parser
    from qrl.train.host_loop import HostStepper

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variant", default="nature")
    p.add_argument("--protocol", default="paper", help="experiments.atari's --protocol")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--top", type=int, default=12)
    args = p.parse_args(argv)
    run_args = parser().parse_args(
        ["--variant", args.variant, "--protocol", args.protocol, "--game", "breakout",
         "--seeds", "1", "--frames", "100000", "--learning-starts", "64", "--buffer", "5000",
         "--no-tensorboard"])
    stepper = HostStepper(config_from_args(run_args))
    stepper.advance(0, 200)
    step = jnp.int32(300)

    def learn():
        stepper.state = stepper._learn(stepper.state, step)
        jax.block_until_ready(stepper.state.train.params)

    obs = jnp.asarray(stepper.obs.reshape(1, 1, *stepper.obs.shape[1:]))
    eps = jnp.full((1,), 0.1)

    def act():
        jax.block_until_ready(stepper._act(stepper.state.train.params, stepper.state.key,
                                           obs, eps)[1])

    learn_ms, act_ms = median_ms(learn, args.repeats), median_ms(act, 5 * args.repeats)
    t = time.perf_counter()
    stepper.advance(300, 100)
    loop_ms = 1e3 * (time.perf_counter() - t)
    print(json.dumps({"variant": args.variant, "protocol": args.protocol,
                      "learn_ms": learn_ms, "act_ms": act_ms,
                      "100_steps_ms": round(loop_ms, 1),
                      "outside_updates_per_step_ms": round((loop_ms - 25 * learn_ms) / 100, 2),
                      "machine": machine()}), flush=True)
    names = op_names(stepper._learn.lower(stepper.state, step).compile().as_text())
    for name, ms in top_ops(learn, 5, args.top):
        print(json.dumps({"op": name, "from": names.get(name, "?"), "ms_per_update": ms}),
              flush=True)


if __name__ == "__main__":
    main()

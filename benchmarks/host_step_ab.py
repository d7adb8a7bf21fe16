"""The Atari replay's draw before and after the 2026-12-21 change, side by side in one
process (interleaved repeats, so that a shared machine's drift hits both alike).

    python -m benchmarks.host_step_ab --capacities 100000 750000 1000000
    python -m benchmarks.host_step_ab --steps-at 750000 --variants nature D5D

"before": the batch's entries found with one cumsum + searchsorted over every stored entry;
"after": the library's two-level search (per-block counts, then one block per draw). Both
draw the same entries (checked). The first form times `frame_buffer.sample` (batch 32) on
a full, wrapped buffer of 1x1 frames (the draw's cost depends on the capacity, not on the
frame size); the second times whole agent steps of the Breakout host loop (Dopamine's
recipe, one seed) with a replay of that capacity (84x84 frames: ~7 KB per frame, twice,
so mind the memory).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.simulator import machine


def flat_nth_valid(mask: jax.Array, key: jax.Array, batch_size: int) -> jax.Array:
    """The draw before the change: one cumsum over every entry, then searchsorted."""
    counts = jnp.cumsum(mask, dtype=jnp.int32)
    r = jax.random.randint(key, (batch_size,), 0, jnp.maximum(counts[-1], 1))
    return jnp.minimum(jnp.searchsorted(counts, r, side="right"), mask.shape[0] - 1)


def stepper(variant: str, buffer: int, before: bool):
    """A Breakout host stepper (Dopamine's recipe, one seed), built as before/after."""
    from experiments.atari import config_from_args, parser
    from qrl.agents import frame_buffer
    from qrl.train.host_loop import HostStepper

    saved = frame_buffer._nth_valid
    if before:
        frame_buffer._nth_valid = flat_nth_valid
    try:
        s = HostStepper(config_from_args(parser().parse_args(
            ["--variant", variant, "--protocol", "dopamine", "--game", "breakout", "--seeds",
             "1", "--frames", "1000000", "--learning-starts", "64", "--buffer", str(buffer),
             "--no-tensorboard"])))
        s.advance(0, 200)  # fills past learning start, compiles everything
        s.advance(200, 8)
    finally:
        frame_buffer._nth_valid = saved
    return s


def draws(capacities: list[int], repeats: int) -> None:
    """One JSON line per capacity: ms per `sample` call before/after."""
    from qrl.agents import frame_buffer as fb

    for capacity in capacities:
        state = fb.init(capacity, 1, (1, 1), 4)
        state = state.replace(valid=jnp.ones_like(state.valid),
                              first=state.first.at[:, ::2500].set(True),
                              size=jnp.int32(capacity), pos=jnp.int32(capacity // 3),
                              reward=jnp.arange(capacity, dtype=jnp.float32)[None])  # ids
        saved, fns = fb._nth_valid, {}
        try:
            for name, nth in (("before", flat_nth_valid), ("after", saved)):
                fb._nth_valid = nth
                # a new function each time: jit's trace cache would reuse the first trace
                fns[name] = jax.jit(lambda s, k: fb.sample(s, k, 32)).lower(
                    state, jax.random.key(0)).compile()
        finally:
            fb._nth_valid = saved
        ms: dict[str, list[float]] = {"before": [], "after": []}
        for i in range(repeats):
            for name, fn in fns.items():
                start = time.perf_counter()
                jax.block_until_ready(fn(state, jax.random.key(i)))
                ms[name].append(1e3 * (time.perf_counter() - start))
        same = all(bool(jnp.array_equal(fns["before"](state, jax.random.key(i)).reward,
                                        fns["after"](state, jax.random.key(i)).reward))
                   for i in range(repeats))
        b, a = float(np.median(ms["before"])), float(np.median(ms["after"]))
        print(json.dumps({"capacity": capacity, "before_ms_per_draw": round(b, 2),
                          "after_ms_per_draw": round(a, 2), "speedup": round(b / a, 1),
                          "same_draws": same, "machine": machine()}), flush=True)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--capacities", type=int, nargs="*", default=[100_000, 750_000, 1_000_000])
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--steps-at", type=int, help="also time agent steps at this capacity")
    p.add_argument("--variants", nargs="+", default=["nature", "D5D"])
    p.add_argument("--blocks", type=int, default=6)
    p.add_argument("--steps", type=int, default=200, help="agent steps per block")
    args = p.parse_args(argv)
    draws(args.capacities, args.repeats)
    if args.steps_at:
        steps(args.variants, args.steps_at, args.blocks, args.steps)


def steps(variants: list[str], buffer: int, blocks: int, n: int) -> None:
    """One JSON line per variant: ms per agent step before/after."""
    for variant in variants:
        runs = {"before": stepper(variant, buffer, True),
                "after": stepper(variant, buffer, False)}
        ms: dict[str, list[float]] = {"before": [], "after": []}
        t0 = 208
        for _ in range(blocks):
            for name, s in runs.items():
                start = time.perf_counter()
                s.advance(t0, n)
                jax.block_until_ready(s.state.train.params)
                ms[name].append(1e3 * (time.perf_counter() - start) / n)
            t0 += n
        same = all(bool(jnp.array_equal(a, b)) for a, b in zip(
            jax.tree.leaves(runs["before"].state.train.params),
            jax.tree.leaves(runs["after"].state.train.params), strict=True))
        b, a = float(np.median(ms["before"])), float(np.median(ms["after"]))
        print(json.dumps({"variant": variant, "buffer": buffer,
                          "before_ms_per_step": round(b, 2), "after_ms_per_step": round(a, 2),
                          "speedup": round(b / a, 2), "same_params": same,
                          "machine": machine()}), flush=True)
        del runs


if __name__ == "__main__":
    main()

"""Game steps per second of the two Atari envs, side by side in one process:
`python -m benchmarks.atari_envs [--game breakout] [--envs 1 4] [--steps 2000]`."""

from __future__ import annotations

import time

import numpy as np

from benchmarks._help import parser
from qrl.envs.atari import make_atari
from qrl.envs.atari_python import AtariPyEnv


def steps_per_second(env, steps: int, seed: int = 0) -> float:
    """Random-action game steps per second (all games together), after a reset."""
    rng = np.random.default_rng(seed)
    env.reset()
    actions = rng.integers(0, env.n_actions, (steps, env.num_envs))
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return steps * env.num_envs / (time.perf_counter() - start)


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--game", default="breakout")
    p.add_argument("--envs", type=int, nargs="+", default=[1, 4])
    p.add_argument("--steps", type=int, default=2_000)
    args = p.parse_args()
    for n in args.envs:
        with make_atari(args.game, n) as vec, AtariPyEnv(args.game, n) as py:
            v, q = steps_per_second(vec, args.steps), steps_per_second(py, args.steps)
        print(f"{args.game} envs={n}: vector {v:,.0f} steps/s, python {q:,.0f} steps/s "
              f"(vector/python {v / q:.1f}x)")


if __name__ == "__main__":
    main()

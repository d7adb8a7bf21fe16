"""PureJaxRL's own `purejaxrl/ppo.py` on its CartPole-v1 config, unmodified: seeds vmapped.

    PEER_PYTHON benchmarks/peers/purejaxrl_ppo_peer.py PUREJAXRL_CHECKOUT \
        --steps 500000 --seeds 0 1 2 3

Imports the checkout's `make_train` and runs its `__main__` config (LR 2.5e-4, 4 envs x 128
steps, 4 epochs x 4 minibatches, GAE 0.95, clip 0.2, entropy 0.01, value 0.5, grad norm 0.5,
tanh, annealed rate) with `TOTAL_TIMESTEPS` = --steps and DEBUG off, the seeds vmapped in one
jitted call as its README does (`jax.jit(jax.vmap(make_train(config)))`, key
`PRNGKey(seed)` per seed). Its `wrappers.py` imports brax and navix at the top for other
wrappers that ppo.py does not use; they are stand-in empty modules here so that the peer's
venv needs neither (nothing of theirs is called). Prints one JSON line: compile and run
walls, steps/s, and per seed the episode returns against env steps (all envs counted).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import types
from pathlib import Path

CONFIG = {
    "LR": 2.5e-4, "NUM_ENVS": 4, "NUM_STEPS": 128, "TOTAL_TIMESTEPS": 5e5, "UPDATE_EPOCHS": 4,
    "NUM_MINIBATCHES": 4, "GAMMA": 0.99, "GAE_LAMBDA": 0.95, "CLIP_EPS": 0.2, "ENT_COEF": 0.01,
    "VF_COEF": 0.5, "MAX_GRAD_NORM": 0.5, "ACTIVATION": "tanh", "ENV_NAME": "CartPole-v1",
    "ANNEAL_LR": True, "DEBUG": False,
}  # ppo.py's __main__ config, DEBUG off (its callback prints every episode)


def stub_unused_imports() -> None:
    """Empty brax / navix modules for wrappers.py's top-level imports (unused by ppo.py)."""
    for name in ("brax", "brax.envs", "brax.envs.wrappers", "brax.envs.wrappers.training",
                 "navix"):
        if name not in sys.modules:
            sys.modules[name] = types.ModuleType(name)
    training = sys.modules["brax.envs.wrappers.training"]
    training.EpisodeWrapper = training.AutoResetWrapper = object
    sys.modules["brax"].envs = sys.modules["brax.envs"]
    sys.modules["brax.envs"].State = object
    sys.modules["brax.envs"].Env = object


def episodes(info: dict, seed_index: int, num_envs: int, num_steps: int) -> list:
    """[(env step at the episode's end, return)] of one seed, in step order."""
    import numpy as np

    done = np.asarray(info["returned_episode"][seed_index])          # [U, T, E]
    ret = np.asarray(info["returned_episode_returns"][seed_index])   # [U, T, E]
    u, t, e = np.nonzero(done)
    step = (u * num_steps + t + 1) * num_envs  # env steps taken by all envs so far
    order = np.lexsort((e, step))
    return [(int(step[i]), float(ret[u[i], t[i], e[i]])) for i in order]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("purejaxrl", type=Path, help="a checkout of luchris429/purejaxrl")
    p.add_argument("--steps", type=int, default=500_000, help="TOTAL_TIMESTEPS per seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    args = p.parse_args()

    stub_unused_imports()
    sys.path.insert(0, str(args.purejaxrl / "purejaxrl"))
    import jax
    from ppo import make_train

    config = dict(CONFIG, TOTAL_TIMESTEPS=float(args.steps))
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in args.seeds])
    train = jax.jit(jax.vmap(make_train(config)))
    start = time.perf_counter()
    compiled = train.lower(keys).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    out = jax.block_until_ready(compiled(keys))
    run_s = time.perf_counter() - start
    info = out["metrics"]
    steps = config["NUM_UPDATES"] * config["NUM_STEPS"] * config["NUM_ENVS"]
    print(json.dumps({
        "peer": "purejaxrl", "seeds": args.seeds, "steps": int(steps),
        "compile_s": round(compile_s, 2), "run_s": round(run_s, 2),
        "wall_s": round(compile_s + run_s, 2),
        "steps_per_s": round(len(args.seeds) * steps / run_s, 1),
        "jax": jax.__version__,
        "episodes": {str(s): episodes(info, i, config["NUM_ENVS"], config["NUM_STEPS"])
                     for i, s in enumerate(args.seeds)}}), flush=True)


if __name__ == "__main__":
    main()

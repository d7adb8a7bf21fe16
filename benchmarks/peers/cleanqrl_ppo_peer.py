"""CleanQRL's own `ppo_quantum.py` on its CartPole benchmark config, unmodified: one seed.

    benchmarks/peers/.venv-cleanqrl/bin/python benchmarks/peers/cleanqrl_ppo_peer.py \
        CLEANQRL_CHECKOUT OUT_DIR --steps 3200 --seed 0 [--device lightning.qubit]

Loads configs/benchmarks/ppo_quantum_cartpole.yaml, turns wandb and model saving off, sets
`total_timesteps`, `seed`, the device and the report folder, fixes torch to one thread and
calls the script's `ppo_quantum(config)`. The only addition is a clock: `gym.make` is
wrapped so that every env step's time is noted. Prints one JSON line: wall, env steps/s
(all envs) and the episode returns against env steps (its `result.json`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

CONFIG = "configs/benchmarks/ppo_quantum_cartpole.yaml"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cleanqrl", help="a checkout of georgkruse/cleanqrl")
    p.add_argument("out", help="the folder for the script's result.json")
    p.add_argument("--steps", type=int, default=3200, help="total_timesteps (all envs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="PennyLane device (default: the config's)")
    p.add_argument("--diff-method", default=None, help="default: the config's")
    args = p.parse_args()

    import gymnasium as gym
    import torch
    import yaml

    torch.set_num_threads(1)
    clock: list[float] = []
    make = gym.make

    class StepClock(gym.Wrapper):
        def step(self, action):
            out = self.env.step(action)
            clock.append(time.perf_counter())
            return out

    gym.make = lambda *a, **k: StepClock(make(*a, **k))
    sys.path.insert(0, os.path.join(args.cleanqrl, "cleanqrl"))
    from ppo_quantum import ppo_quantum

    with open(os.path.join(args.cleanqrl, CONFIG)) as f:
        config = yaml.safe_load(f)
    config.update(wandb=False, save_model=False, total_timesteps=args.steps, seed=args.seed,
                  path=args.out, trial_name=f"seed{args.seed}")
    if args.device:
        config["device"] = args.device
    if args.diff_method:
        config["diff_method"] = args.diff_method
    os.makedirs(args.out, exist_ok=True)
    start = time.perf_counter()
    ppo_quantum(config)
    wall = time.perf_counter() - start

    episodes = []
    with open(os.path.join(args.out, "result.json")) as f:
        for line in f:
            rec = json.loads(line)
            if "episode_reward" in rec:
                episodes.append((int(rec["global_step"]), float(rec["episode_reward"])))
    print(json.dumps({"peer": "cleanqrl", "seed": args.seed, "steps": len(clock),
                      "device": config["device"], "diff_method": config["diff_method"],
                      "wall_s": round(wall, 2), "steps_per_s": round(len(clock) / wall, 2),
                      "episodes": episodes}))


if __name__ == "__main__":
    main()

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

import json
import os
import time

from cleanqrl_dqn_peer import arguments, clocked_env_steps, script_config  # beside this file

CONFIG = "configs/benchmarks/ppo_quantum_cartpole.yaml"


def main() -> None:
    args = arguments(__doc__, 3200)
    clock = clocked_env_steps()
    config = script_config(args, CONFIG)
    from ppo_quantum import ppo_quantum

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

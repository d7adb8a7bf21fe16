"""Do two source trees train byte-identically? Runs the same short runs in each and diffs
their metrics and checkpoints (fps and wall-time fields aside).

    python -m benchmarks.byte_identity BEFORE_TREE AFTER_TREE --work /tmp/x [--case mlp ...]

A tree is a checkout of qrl (e.g. `git worktree add /tmp/before f25eb30`); each run is
`python -m experiments.<cli> ...` with that tree first on PYTHONPATH, its run folder under
`--work/<tree label>/<case>`. A run folder already there is reused (delete it to rerun).
Compared: every metrics/*.jsonl line (fields named fps or wall* dropped) and every array
of every checkpoint (dtype, shape and bytes); one line per case, exit 1 on any difference.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._help import parser

SHORT = ["--seeds", "2", "--no-tensorboard"]
CASES: dict[str, list[str]] = {
    "mlp": ["experiments.cartpole", "--variant", "mlp", "--steps", "2000", "--chunk", "500",
            "--eval-every", "1000", *SHORT],
    "D5D": ["experiments.cartpole", "--variant", "D5D", "--steps", "2000", "--chunk", "500",
            "--eval-every", "1000", *SHORT],
    "D5D-heisenberg": ["experiments.cartpole", "--variant", "D5D", "--engine", "heisenberg",
                       "--steps", "1000", "--chunk", "500", "--eval-every", "1000", *SHORT],
    "C5Q": ["experiments.minatar", "--variant", "C5Q", "--steps", "600", "--chunk", "200",
            "--eval-every", "0", "--envs", "2", *SHORT],
    "D5Q-atari": ["experiments.atari", "--variant", "D5Q", "--atari-env", "python",
                  "--frames", "800", "--learning-starts", "64", "--eval-episodes", "1",
                  "--eval-max-steps", "50", "--checkpoint-every", "100", "--buffer", "1000",
                  *SHORT],
}


def run_case(tree: Path, out: Path, args: list[str]) -> None:
    """`python -m args...` from `tree` (its code first on the path), run folder `out`."""
    if (out / "results.json").is_file():
        return
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", *args, "--out", str(out)]
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} in {tree} failed:\n{done.stderr[-2000:]}")


def metrics(folder: Path) -> dict[str, list[dict[str, Any]]]:
    """Each metrics file's records without their fps and wall-time fields."""
    kept = {}
    for path in sorted((folder / "metrics").glob("*.jsonl")):
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        kept[path.name] = [{k: v for k, v in r.items()
                            if k != "fps" and not k.startswith("wall")} for r in rows]
    return kept


def checkpoints(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    """{step: {array path: array}} of every checkpoint in the run folder."""
    import jax
    import orbax.checkpoint as ocp

    found = {}
    for step in sorted((folder / "checkpoints").iterdir(), key=lambda p: p.name):
        if not (step / "state").is_dir():
            continue
        tree = ocp.PyTreeCheckpointer().restore(step / "state")
        leaves = jax.tree_util.tree_leaves_with_path(tree)
        found[step.name] = {jax.tree_util.keystr(p): np.asarray(x) for p, x in leaves}
    return found


def differences(a: Path, b: Path) -> list[str]:
    """What differs between run folders `a` and `b` (empty: byte-identical)."""
    out = []
    ma, mb = metrics(a), metrics(b)
    if ma.keys() != mb.keys():
        out.append(f"metrics files {sorted(ma)} vs {sorted(mb)}")
    for name in sorted(ma.keys() & mb.keys()):
        ra, rb = ma[name], mb[name]
        if len(ra) != len(rb):
            out.append(f"{name}: {len(ra)} vs {len(rb)} records")
        bad = [i for i, (x, y) in enumerate(zip(ra, rb, strict=False)) if x != y]
        if bad:
            i = bad[0]
            fields = sorted(k for k in ra[i].keys() | rb[i].keys()
                            if ra[i].get(k) != rb[i].get(k))
            out.append(f"{name}: {len(bad)} records differ, first line {i + 1} in {fields}: "
                       f"{[ra[i].get(k) for k in fields]} vs {[rb[i].get(k) for k in fields]}")
    ca, cb = checkpoints(a), checkpoints(b)
    if ca.keys() != cb.keys():
        out.append(f"checkpoint steps {sorted(ca)} vs {sorted(cb)}")
    for step in sorted(ca.keys() & cb.keys()):
        xa, xb = ca[step], cb[step]
        if xa.keys() != xb.keys():
            out.append(f"checkpoint {step}: arrays {sorted(xa.keys() ^ xb.keys())} in one only")
        for key in sorted(xa.keys() & xb.keys()):
            u, v = xa[key], xb[key]
            if u.dtype != v.dtype or u.shape != v.shape or u.tobytes() != v.tobytes():
                out.append(f"checkpoint {step} {key}: differs ({u.dtype}{u.shape} vs "
                           f"{v.dtype}{v.shape})")
    return out


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("before", type=Path, help="source tree of the reference runs")
    p.add_argument("after", type=Path, help="source tree compared with it")
    p.add_argument("--work", type=Path, required=True, help="folder of the run folders")
    p.add_argument("--case", nargs="+", choices=list(CASES), default=list(CASES),
                   help="the runs compared")
    args = p.parse_args(argv)
    if args.before.resolve().name == args.after.resolve().name:
        p.error("the two trees' folders need different names (they label the run folders)")
    failed = 0
    for case in args.case:
        folders = []
        for tree in (args.before, args.after):
            out = args.work / tree.resolve().name / case
            run_case(tree.resolve(), out, CASES[case])
            folders.append(out)
        found = differences(*folders)
        failed += bool(found)
        print(f"{case}: " + ("identical" if not found else "DIFFERS\n  " + "\n  ".join(found)),
              flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""One prepared check of a GPU machine, written as ONE JSON file: the device, agreement with
Cirq and between the gradients, simulator and Atari-training timings, and the projected
device-hours of the paper's protocol.

    python -m benchmarks.gpu --out runs/gpu-check            # at most 8 minutes on one GPU
    python -m benchmarks.gpu --out runs/gpu-check --quick    # a small version, anywhere

Each section (and each training variant) runs in its own process under its own time box,
so an exception, a crash or a hang in one is recorded in the JSON and the rest goes on;
no section starts once the overall budget is nearly spent. The JSON is rewritten after
every section, so a killed check still leaves what it measured.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from benchmarks._help import parser

RESULT = "gpu_check.json"
FULL_VARIANTS = ("D5Q", "D10Q", "D15Q", "C15Q", "classical", "nature", "pong-reupload")
QUICK_VARIANTS = ("D5Q",)
RESERVE_S = 15.0  # kept back from the budget for the last process's start and the estimate
MIN_BOX_S = 10.0  # a section with less time than this left is skipped
QUICK_XLA_FLAGS = "--xla_backend_optimization_level=0"
SECTION_NAMES = ("device", "cirq", "gradients", "simulator", "train")


@dataclass(frozen=True)
class Step:
    """One child process: a section (with its argument) and its time box in seconds."""

    section: str
    arg: str | None
    box_s: float

    @property
    def key(self) -> str:
        return self.section if self.arg is None else f"{self.section}:{self.arg}"


def plan(quick: bool) -> list[Step]:
    """The steps in order, boxes summing to under the 8-minute budget (quick: 3 minutes)."""
    if quick:
        boxes = {"device": 30, "cirq": 40, "gradients": 40, "simulator": 40}
        train = [Step("train", v, 60) for v in QUICK_VARIANTS]
    else:
        # 445 s in all (the budget 470 s less the 15 s reserve, 10 s to spare); the Pong
        # entry's 30 s came from cirq (-5), gradients (-10) and simulator (-15)
        boxes = {"device": 20, "cirq": 40, "gradients": 50, "simulator": 65}
        train = [Step("train", v, b) for v, b in zip(FULL_VARIANTS,
                                                      (30, 35, 50, 55, 35, 35, 30),
                                                      strict=True)]
    return [Step(s, None, b) for s, b in boxes.items()] + train


def read_rows(path: Path) -> list[dict]:
    """The JSON lines a child wrote (a half-written last line is dropped)."""
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return rows


def run_step(step: Step, box_s: float, quick: bool, work: Path) -> dict:
    """Run one step in a child process under its time box; its status and rows."""
    rows_path = work / f"{step.key.replace(':', '-')}.jsonl"
    cmd = [sys.executable, "-m", "benchmarks.gpu", "--section", step.section,
           "--rows", str(rows_path)] + (["--arg", step.arg] if step.arg else []) + (
           ["--quick"] if quick else [])
    env = dict(os.environ)
    if quick:  # compile fast: --quick's timings mean nothing anyway
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {QUICK_XLA_FLAGS}".strip()
    start = time.perf_counter()
    out: dict = {"box_s": round(box_s, 1)}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=box_s, env=env)
        if proc.returncode:
            out.update(status="error", returncode=proc.returncode,
                       stderr_tail=proc.stderr.strip().splitlines()[-8:])
        else:
            out["status"] = "ok"
    except subprocess.TimeoutExpired:
        out.update(status="timeout", error=f"stopped by its {box_s:.0f} s time box")
    out["wall_s"] = round(time.perf_counter() - start, 2)
    out["rows"] = read_rows(rows_path)
    if out["status"] == "ok" and any("error" in r for r in out["rows"]):
        out["status"] = "partial"
    return out


def child(section: str, arg: str | None, rows: Path, quick: bool) -> None:
    """Run one section in this process, appending each row to `rows` as it is measured."""
    from benchmarks.gpu_checks import FULL, QUICK, SECTIONS

    if section not in SECTIONS:
        raise ValueError(f"unknown section {section!r}; valid: {', '.join(SECTIONS)}")
    sizes = QUICK if quick else FULL
    gen = SECTIONS[section](sizes, arg) if arg else SECTIONS[section](sizes)
    with rows.open("a") as f:
        for row in gen:
            f.write(json.dumps(row, default=str) + "\n")
            f.flush()


def check(out_dir: Path, quick: bool, budget_s: float, skip: tuple[str, ...] = (),
          command: str = "python -m benchmarks.gpu") -> dict:
    """Run every step (but those of the `skip` sections) within `budget_s`, writing
    `out_dir`/gpu_check.json after each."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / RESULT
    t0 = time.perf_counter()
    result: dict = {"schema": 1, "quick": quick, "budget_s": budget_s, "device": None,
                    "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    "command": command,
                    "plan": [asdict(s) for s in plan(quick)], "sections": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for step in plan(quick):
            left = budget_s - RESERVE_S - (time.perf_counter() - t0)
            box = min(step.box_s, left)
            if step.section in skip:
                result["sections"][step.key] = {"status": "skipped", "error": "--skip"}
            elif left < MIN_BOX_S:
                result["sections"][step.key] = {"status": "skipped",
                                                "error": f"budget: {max(left, 0):.0f} s left"}
            else:
                result["sections"][step.key] = run_step(step, box, quick, Path(tmp))
                print(f"{step.key}: {result['sections'][step.key]['status']} "
                      f"({result['sections'][step.key]['wall_s']} s)", flush=True)
            if step.section == "device":
                result["device"] = device_row(result["sections"][step.key], quick)
            write(path, result, t0)
    try:
        from benchmarks.gpu_estimate import protocol_estimate
        result["estimate"] = protocol_estimate(train_rows(result), result["device"])
    except Exception as err:  # noqa: BLE001 - the measurements are kept regardless
        result["estimate"] = {"error": f"{type(err).__name__}: {err}"}
    write(path, result, t0)
    return result


def device_row(section: dict, quick: bool) -> dict | None:
    """The device section's main row, printed; a warning if a full check found no GPU."""
    row = next((r for r in section.get("rows", []) if r.get("item") == "device"), None)
    if row is None or "error" in row:
        print("device: unknown (the device section failed)", flush=True)
        return row
    print(f"device: {row['machine']}, {row.get('device_memory_bytes') or 0:,} bytes", flush=True)
    if row["platform"] == "cpu" and not quick:
        row["warning"] = "JAX sees no GPU: every figure here is a CPU figure"
        print(f"WARNING: {row['warning']} (is JAX's CUDA build installed?)", flush=True)
    return row


def train_rows(result: dict) -> list[dict]:
    """The training measurements that finished."""
    return [r for key, s in result["sections"].items() if key.startswith("train:")
            for r in s.get("rows", []) if "frames_per_s_per_seed" in r]


def write(path: Path, result: dict, t0: float) -> None:
    """Write the JSON atomically, with the wall time so far."""
    result["wall_s"] = round(time.perf_counter() - t0, 2)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1, default=str))
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__)
    p.add_argument("--out", type=Path, help="folder for gpu_check.json")
    p.add_argument("--quick", action="store_true", help="tiny sizes, a few steps: any machine")
    p.add_argument("--skip", nargs="+", default=[], choices=SECTION_NAMES,
                   help="sections not to run (recorded as skipped)")
    p.add_argument("--budget-s", type=float, default=None,
                   help="overall time budget (default 470 s; 180 s with --quick)")
    p.add_argument("--section", help=argparse.SUPPRESS)  # child mode
    p.add_argument("--arg", help=argparse.SUPPRESS)
    p.add_argument("--rows", type=Path, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.section:
        child(args.section, args.arg, args.rows, args.quick)
        return 0
    if args.out is None:
        p.error("--out DIR is required")
    budget = args.budget_s or (180.0 if args.quick else 470.0)
    if budget <= RESERVE_S + MIN_BOX_S:
        p.error(f"--budget-s must be above {RESERVE_S + MIN_BOX_S:.0f}, got {budget:g}")
    command = " ".join(["python -m benchmarks.gpu", *(sys.argv[1:] if argv is None else argv)])
    result = check(args.out, args.quick, budget, tuple(args.skip), command)
    est = result.get("estimate", {})
    print(f"wrote {args.out / RESULT} ({result['wall_s']} s); "
          f"protocol estimate: {est.get('total_hours')} device-hours for "
          f"{est.get('measured_jobs')} of {est.get('jobs_total')} jobs")
    return 0


if __name__ == "__main__":
    sys.exit(main())

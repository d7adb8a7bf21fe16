"""The paper protocol's device-hours from `benchmarks.gpu`'s training rates, with the
sweep's own arithmetic (`qrl.sweep.plan.estimate_hours`, as `--estimate-from` uses it).

Each of the 26 jobs takes the rate of the measured variant closest to it: itself, else the
same encoder and qubit count with the quantum readout, else any measured variant of its
qubit count. The rates were measured on Breakout and are used for Pong too.
"""

from __future__ import annotations

from pathlib import Path

from qrl.models.variants import parse_variant
from qrl.sweep.plan import estimate_hours, format_estimate, make_plan
from qrl.train.runs import Run


def proxy(variant: str, measured: dict[str, float]) -> str | None:
    """The measured variant whose rate stands in for `variant` (None if none fits)."""
    if variant in measured:
        return variant
    v = parse_variant(variant)
    if not v.hybrid:
        return None
    for name in (f"{v.encoder[0].upper()}{v.qubits}Q", f"D{v.qubits}Q", f"C{v.qubits}Q"):
        if name in measured:
            return name
    return None


def protocol_estimate(rows: list[dict], device: dict | None) -> dict:
    """Device-hours of the paper protocol's 26 jobs (5 seeds x 10M frames) at these rates."""
    measured = {r["variant"]: float(r["frames_per_s_per_seed"]) for r in rows
                if r.get("frames_per_s_per_seed")}
    jobs = make_plan("paper")
    runs, proxies = [], {}
    for job in jobs:
        name = proxy(job.variant, measured)
        proxies[job.name] = name
        if name is None:
            continue
        runs.append(Run(Path(f"measured/{name}-breakout"),
                        {"variant": job.variant, "game": job.game}, "finished",
                        {0: [{"fps": measured[name]}]}))
    table = estimate_hours(jobs, runs)
    known = [h for _, _, h in table if h is not None]
    seeds = {r["variant"]: r.get("seeds") for r in rows}
    return {
        "device": None if device is None else device.get("machine"),
        "rates_frames_per_s_per_seed": measured, "rates_seeds": seeds,
        "jobs": [{"job": j.name, "proxy": proxies[j.name], "seeds": j.seeds,
                  "frames": j.frames, "hours": None if h is None else round(h, 2)}
                 for j, _, h in table],
        "jobs_total": len(table), "measured_jobs": len(known),
        "total_hours": round(sum(known), 1),
        "lines": format_estimate(table),
        "note": "one device per job; rates from benchmarks.train_throughput on Breakout "
                "(short runs, small buffer), used for Pong too",
    }

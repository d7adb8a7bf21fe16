"""The headline rows `make results` reruns, and their tables in docs/results/ pages.

Each row is one real CLI command (no engine flags: the defaults) whose run folder is read back
with `qrl.train.runs`; each page holds its table between `<!-- results:NAME -->` and
`<!-- /results:NAME -->`, and only that span is rewritten.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qrl.errors import ConfigError
from qrl.train.runs import load_results, read_json, run_status

TIMINGS = "timings.json"  # {row key: {"command", "wall_s", "returncode"}} in the results folder


@dataclass(frozen=True)
class Row:
    """One headline measurement: the command that makes it and the table it goes into."""

    key: str  # run folder name, unique
    table: str  # marker name; also the page docs/results/<page>
    page: str
    label: str
    module: str
    args: tuple[str, ...]
    quick: tuple[str, ...]  # appended under --quick: a tiny budget
    quick_replaces: bool = False  # under --quick, `quick` replaces `args` instead

    def argv(self, quick: bool) -> list[str]:
        """The CLI's arguments (without --out)."""
        if quick and self.quick_replaces:
            return list(self.quick)
        return [*self.args, *(self.quick if quick else ())]

    def command(self, quick: bool) -> str:
        """The command as a user types it."""
        return " ".join(["python -m", self.module, *self.argv(quick)])


_CARTPOLE_QUICK = ("--steps", "1000", "--eval-every", "1000")
_MINATAR_QUICK = ("--steps", "1000", "--eval-every", "1000", "--seeds", "1")
ROWS: tuple[Row, ...] = (
    Row("cartpole-D5D", "cartpole", "cartpole.md", "D5D (hybrid)", "experiments.cartpole",
        ("--variant", "D5D", "--seeds", "5"), _CARTPOLE_QUICK),
    Row("cartpole-mlp", "cartpole", "cartpole.md", "mlp (classical)", "experiments.cartpole",
        ("--variant", "mlp", "--seeds", "5"), _CARTPOLE_QUICK),
    Row("minatar-C5Q", "minatar", "minatar.md", "C5Q (hybrid)", "experiments.minatar",
        ("--variant", "C5Q"), _MINATAR_QUICK),
    Row("minatar-minatar", "minatar", "minatar.md", "minatar (classical)", "experiments.minatar",
        ("--variant", "minatar"), _MINATAR_QUICK),
    Row("gradient-variance", "gradient-variance", "gradient-variance.md", "gradient variance",
        "experiments.gradient_variance",
        ("--qubits", "2", "4", "6", "8", "10", "12", "--samples", "200", "--no-progress"),
        ("--qubits", "4", "6", "--samples", "8", "--boot", "20", "--no-progress"),
        quick_replaces=True),
)
TABLES = tuple(dict.fromkeys(r.table for r in ROWS))


def select(keys: Sequence[str] | None) -> tuple[Row, ...]:
    """The rows named by key or table name (all of them for None or empty)."""
    if not keys:
        return ROWS
    known = {r.key for r in ROWS} | set(TABLES)
    unknown = [k for k in keys if k not in known]
    if unknown:
        raise ConfigError(f"unknown results row {unknown[0]!r}; choose from "
                          f"{', '.join(sorted(known))}")
    return tuple(r for r in ROWS if r.key in keys or r.table in keys)


def machine() -> str:
    """CPU model and core count, e.g. "AMD EPYC, 2 cores (x86_64)"."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores ({platform.machine()})"


def finished(run_dir: Path, row: Row) -> bool:
    """Whether `run_dir` holds this row's finished result."""
    if row.module == "experiments.gradient_variance":
        return (run_dir / "gradient_variance.json").is_file()
    return run_status(run_dir) == "finished"


# ---- tables -----------------------------------------------------------------------------

def _num(x: Any, digits: int = 0) -> str:
    if not isinstance(x, int | float) or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:,.{digits}f}"


def _seconds(timing: dict[str, Any] | None) -> str:
    return _num((timing or {}).get("wall_s")) + " s" if timing else "-"


def _training_line(row: Row, run_dir: Path, timing: dict[str, Any] | None, quick: bool,
                   solved: bool) -> str:
    results = load_results(run_dir) or {}
    per_seed = ", ".join(_num(v, 2 if not solved else 0)
                         for v in results.get("mean_last100_return", []))
    evals = ", ".join(_num(v, 1) for v in results.get("final_eval_return", []))
    frames = results.get("frames")
    seeds = results.get("seeds")
    cells = [row.label, f"`{row.command(quick)}`", _num(seeds), _num(frames),
             _seconds(timing), _num(results.get("wall_s")) + " s" if results else "-"]
    if solved:
        at = [f for f in results.get("solved_at_frames", []) if isinstance(f, int | float)]
        reached = f"{results.get('seeds_solved', len(at))} of {_num(seeds)}"
        if at:
            reached += " (" + ", ".join(f"{f / 1000:.1f}k" for f in at) + ")"
        cells.append(reached)
    cells += [per_seed or "-", evals or "-"]
    return "| " + " | ".join(cells) + " |"


def training_table(rows: Sequence[Row], runs: Path, timings: dict[str, Any], quick: bool) -> str:
    """The markdown table of CartPole or MinAtar rows (CartPole adds "seeds reaching 195")."""
    solved = rows[0].module == "experiments.cartpole"
    head = ["model", "command", "seeds", "env steps per seed", "wall (process)",
            "`results.json` wall"]
    if solved:
        head.append("seeds reaching a 100-episode mean of 195 (at step)")
    head += ["100-episode mean at the end, per seed", "final eval (10 episodes), per seed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += [_training_line(r, runs / r.key, timings.get(r.key), quick, solved) for r in rows
              if finished(runs / r.key, r)]
    return "\n".join(lines)


def gradient_variance_table(row: Row, runs: Path, timings: dict[str, Any], quick: bool) -> str:
    """Fitted slopes of log2 Var per qubit and the variance at the largest n, per family."""
    data = read_json(runs / row.key / "gradient_variance.json") or {}
    rows_by_family: dict[str, list[dict[str, Any]]] = {}
    with open(runs / row.key / "gradient_variance.csv", newline="") as f:
        for r in csv.DictReader(f):
            rows_by_family.setdefault(r["family"], []).append(r)
    lines = [f"Command: `{row.command(quick)}`; wall (process) {_seconds(timings.get(row.key))}.",
             "", "| family | qubits | slope of log2 Var per qubit | reduced chi^2 | "
             "Var at the largest n |", "|---|---|---|---|---|"]
    for family, fit in (data.get("fits") or {}).items():
        last = max(rows_by_family.get(family, []), key=lambda r: int(r["qubits"]), default=None)
        qubits = fit.get("qubits") or []
        var = (f"{float(last['variance']):.2g} ± {float(last['stderr']):.1g} (n = {last['qubits']})"
               if last else "-")
        lines.append(f"| {family} | {min(qubits)}..{max(qubits)} | "
                     f"{_num(fit.get('slope'), 3)} ± {_num(fit.get('slope_se'), 3)} | "
                     f"{_num(fit.get('chi2_red'), 1)} | {var} |")
    return "\n".join(lines)


def table(name: str, rows: Sequence[Row], runs: Path, timings: dict[str, Any], quick: bool,
          header: str) -> str:
    """The whole block written between a page's markers: who measured it, then the table."""
    mine = [r for r in rows if r.table == name]
    body = (gradient_variance_table(mine[0], runs, timings, quick)
            if mine[0].module == "experiments.gradient_variance"
            else training_table(mine, runs, timings, quick))
    return f"{header}\n\n{body}"


# ---- pages ------------------------------------------------------------------------------

def markers(name: str, kind: str = "results") -> tuple[str, str]:
    """The opening and closing marker comments of table `name` (`<!-- kind:name -->`)."""
    return f"<!-- {kind}:{name} -->", f"<!-- /{kind}:{name} -->"


def rewrite(text: str, name: str, block: str, kind: str = "results") -> str:
    """`text` with what lies between table `name`'s markers replaced by `block`; the markers
    and everything outside them unchanged."""
    start, end = markers(name, kind)
    pattern = re.compile(re.escape(start) + r"\n.*?" + re.escape(end), re.DOTALL)
    if len(pattern.findall(text)) != 1:
        raise ConfigError(f"expected one {start} ... {end} pair in the page")
    return pattern.sub(lambda _: f"{start}\n{block.rstrip()}\n{end}", text)


def write_pages(docs: Path, rows: Sequence[Row], runs: Path, quick: bool, header: str,
                partial: bool = False) -> list[Path]:
    """Rewrite the tables of `rows` in `docs` (the docs/results folder); the pages written.
    A table is rewritten only when every one of its rows has finished in `runs` (so a page
    never loses a row), unless `partial`, when the finished ones make the table."""
    timings = read_json(runs / TIMINGS) or {}
    written = []
    for name in dict.fromkeys(r.table for r in rows):
        page = docs / next(r.page for r in rows if r.table == name)
        table_rows = [r for r in ROWS if r.table == name]
        mine = [r for r in table_rows if finished(runs / r.key, r)]
        if not mine or (len(mine) < len(table_rows) and not partial):
            continue
        text = page.read_text()
        page.write_text(rewrite(text, name, table(name, mine, runs, timings, quick, header)))
        written.append(page)
    return written


def save_timing(runs: Path, row: Row, command: str, wall_s: float, returncode: int) -> None:
    """Record one command's process wall time in the results folder's timings.json."""
    timings = read_json(runs / TIMINGS) or {}
    timings[row.key] = {"command": command, "wall_s": round(wall_s, 1), "returncode": returncode}
    (runs / TIMINGS).write_text(json.dumps(timings, indent=1) + "\n")

"""config.json's history in a run folder: `config_history.jsonl` gets one line per start and
resume (time, event, config.json's sha256 and the config applied), so a hand edit of
config.json between a stop and its resume is seen, said, and recorded.

The rule for edits: a field the checkpointed state's layout depends on (`FROZEN`) cannot
change on resume (refused, one line); any other edit (a learning rate, a budget, an
evaluation period) is applied, one line says so, and the history records it."""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

from qrl.errors import ConfigError
from qrl.train.config import RunConfig, renamed
from qrl.train.disk import naming

HISTORY = "config_history.jsonl"
FROZEN = ("seeds", "seed", "env.", "model.", "agent.buffer_size", "agent.optimizer",
          "agent.frame_skip", "algo")
"""Fields (or prefixes) a resume may not change: the checkpoint's layout depends on them."""
FROZEN_PPO = ("agent.num_steps", "agent.max_grad_norm", "agent.group_lrs", "agent.critic",
              "agent.inverse_temperature")
"""Besides, in a PPO run: the rollout buffer's length, the optimizer chain, the critic."""


def flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"agent.learning_rate": 1e-3, ...} from a nested dict."""
    out: dict[str, Any] = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def changes(old: dict[str, Any], new: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """{field: (old, new)} of the fields that differ (a missing field reads as None)."""
    a, b = flat(old), flat(new)
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def last_record(out: Path) -> dict[str, Any] | None:
    """The history's last well-formed line, None if there is none."""
    path = Path(out) / HISTORY
    if path.is_symlink() or not path.is_file():
        return None
    for line in reversed(path.read_text().splitlines()):
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict) and isinstance(record.get("config"), dict):
            return record
    return None


def append(out: Path, config: RunConfig, event: str, edits: dict | None = None,
           resolved: dict[str, Any] | None = None) -> None:
    """Add one line for `event` ("start" or "resume") to the history (links not followed),
    with what this process resolved (a resume may run on another device or commit)."""
    line = {"event": event, "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "sha256": file_sha256(Path(out) / "config.json"), "config": config.to_dict(),
            "resolved": resolved or {}}
    if edits:
        line["edited"] = {k: list(v) for k, v in edits.items()}
    fd = os.open(Path(out) / HISTORY,
                 os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    with naming(Path(out) / HISTORY), os.fdopen(fd, "a") as f:
        f.write(json.dumps(line) + "\n")


def hand_edits(out: Path, config: RunConfig) -> dict[str, tuple[Any, Any]]:
    """The edits of config.json since the last start/resume (refusing frozen fields)."""
    last = last_record(out)
    if last is None or last.get("sha256") == file_sha256(Path(out) / "config.json"):
        return {}
    # as saved; a record written before a field's rename reads with the new name
    edits = changes(renamed(last["config"]), json.loads(json.dumps(config.to_dict())))
    fixed = FROZEN + (FROZEN_PPO if config.algo == "ppo" else ())
    frozen = [k for k in edits if any(k == f or (f.endswith(".") and k.startswith(f))
                                      for f in fixed)]
    if frozen:
        said = ", ".join(f"{k} {edits[k][0]!r} -> {edits[k][1]!r}" for k in frozen)
        raise ConfigError(f"config.json in {out} was edited since the run's last start "
                          f"({said}); the checkpoint depends on these fields, so undo the "
                          "edit or start a new run")
    return edits

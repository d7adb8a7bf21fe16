"""What a run resolved at its start, saved in config.json under "resolved": the backend and
device that ran it, the jax and qrl versions, and the git commit of the code (when known)."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]


def git_commit(repo: Path = REPO) -> str | None:
    """The checkout's commit (with "+dirty" for uncommitted changes), None outside git."""
    try:
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def resolved() -> dict[str, Any]:
    """{backend, device, jax, qrl, commit} of this process."""
    import jax

    import qrl

    device = jax.devices()[0]
    return {"backend": jax.default_backend(), "device": getattr(device, "device_kind", str(device)),
            "devices": jax.device_count(), "jax": jax.__version__, "qrl": qrl.__version__,
            "commit": git_commit()}

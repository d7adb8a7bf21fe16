"""Per-seed JSON-lines metrics and TensorBoard scalars; truncatable to a checkpoint's offsets."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any


def _clean(value: Any) -> Any:
    """JSON-friendly scalars (NaN becomes null)."""
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


FLUSH_S = 10.0  # metrics reach the files at least this often (for plots of running runs)


class RunLogger:
    """Writes `metrics/seed{k}.jsonl` and, optionally, TensorBoard event files under `tb/`."""

    def __init__(self, out: Path, seeds: int, tensorboard: bool = True,
                 offsets: list[int] | None = None, flush_s: float = FLUSH_S) -> None:
        self.flush_s, self._flushed = flush_s, time.monotonic()
        self.dir = Path(out) / "metrics"
        self.dir.mkdir(parents=True, exist_ok=True)
        self._files = []
        for k in range(seeds):
            path = self.dir / f"seed{k}.jsonl"
            f = open(path, "a+b")  # noqa: SIM115 - held open for the run
            if offsets is not None:
                f.truncate(offsets[k])
            f.seek(0, 2)
            self._files.append(f)
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(Path(out) / "tb"))

    def log(self, seed: int, record: dict[str, Any]) -> None:
        """One JSON line for `seed`, and its numeric fields as scalars."""
        record = {k: _clean(v) for k, v in record.items()}
        self._files[seed].write((json.dumps(record) + "\n").encode())
        if time.monotonic() - self._flushed >= self.flush_s:
            self.flush()
        if self._tb is not None:
            kind = record.get("kind", "train")
            step = int(record.get("frames", 0))
            for name, value in record.items():
                if isinstance(value, int | float) and name != "frames":
                    self._tb.add_scalar(f"seed{seed}/{kind}/{name}", value, step)

    def flush(self) -> None:
        """Write the buffered records to the files."""
        for f in self._files:
            f.flush()
        self._flushed = time.monotonic()

    def offsets(self) -> list[int]:
        """Bytes written per seed (saved with checkpoints so a resume can truncate)."""
        self.flush()
        return [f.tell() for f in self._files]

    def close(self) -> None:
        for f in self._files:
            f.close()
        if self._tb is not None:
            self._tb.close()

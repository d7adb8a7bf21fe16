"""Which checkpoints are worth keeping: finite parameters and a loss not already diverging.

The NaN stop comes late: with a huge learning rate the parameters reach ~1e30 many steps
before a NaN appears, and a checkpoint saved in between cannot be trained from. So each
checkpoint records its health (the largest parameter norm and the mean TD loss since the
previous checkpoint, over seeds) and a save is skipped when the parameters are not finite,
their norm grew `NORM_GROWTH` times past the first checkpoint's, or the loss grew
`LOSS_GROWTH` times past the smallest loss of a kept checkpoint: the good checkpoint
before stays the newest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

NORM_GROWTH = 1e4   # a parameter norm this many times the first checkpoint's is diverging
LOSS_GROWTH = 1e6   # a TD loss this many times the smallest kept one is diverging


@jax.jit
def _norms(params: Any) -> jax.Array:
    """[S] the L2 norm of each seed's parameters."""
    sq = [jnp.sum(jnp.square(x.astype(jnp.float32)).reshape(x.shape[0], -1), axis=1)
          for x in jax.tree.leaves(params)]
    return jnp.sqrt(jnp.stack(sq).sum(axis=0))


def params_of(state: Any) -> Any:
    """The online parameters of a loop's state (JAX loop: `state.agent.train`, host loop:
    `state.train`, PPO: `state.runner.learner`)."""
    if hasattr(state, "runner"):
        return state.runner.learner.params
    return getattr(state, "agent", state).train.params


@dataclass(frozen=True)
class Health:
    """What a checkpoint is judged by."""

    param_norm: float          # the largest over seeds (inf if any parameter is not finite)
    loss: float | None         # mean TD loss since the previous checkpoint (None: no updates)

    def to_json(self) -> dict[str, Any]:
        norm = self.param_norm if math.isfinite(self.param_norm) else None
        return {"param_norm": norm, "loss": self.loss}


def health(params: Any, losses: list[float]) -> Health:
    """The health of `params` ([S, ...] leaves) and the TD losses logged since the last save."""
    norm = float(np.max(np.asarray(_norms(params), np.float64)))
    finite = [x for x in losses if x is not None and math.isfinite(x)]
    if len(finite) < len(losses):
        return Health(math.inf if not math.isfinite(norm) else norm, math.inf)
    return Health(norm if math.isfinite(norm) else math.inf,
                  float(np.mean(finite)) if finite else None)


class KeepGood:
    """The reference of a run's kept checkpoints (saved in their meta, so resumes judge by
    the same numbers)."""

    def __init__(self, meta: dict[str, Any] | None = None) -> None:
        ref = (meta or {}).get("health_ref") or {}
        self.norm0 = _pos(ref.get("param_norm"))
        self.min_loss = _pos(ref.get("min_loss"))
        self.kept = (meta or {}).get("health")

    def why_not(self, h: Health) -> str | None:
        """Why a checkpoint of health `h` must not replace the kept one (None: it may)."""
        if not math.isfinite(h.param_norm):
            return "its parameters are not finite"
        if h.loss is not None and not math.isfinite(h.loss):
            return "its TD loss is not finite"
        if self.norm0 is not None and h.param_norm > NORM_GROWTH * self.norm0:
            return (f"its parameter norm {h.param_norm:.3g} is over {NORM_GROWTH:g}x the "
                    f"first checkpoint's {self.norm0:.3g}")
        if self.min_loss is not None and h.loss is not None and \
                h.loss > LOSS_GROWTH * self.min_loss:
            return (f"its TD loss {h.loss:.3g} is over {LOSS_GROWTH:g}x the smallest kept "
                    f"{self.min_loss:.3g}")
        return None

    def keep(self, h: Health) -> dict[str, Any]:
        """Take `h` as the newest kept checkpoint; the meta to save with it."""
        if self.norm0 is None and h.param_norm > 0:
            self.norm0 = h.param_norm
        if h.loss is not None and h.loss > 0:
            self.min_loss = h.loss if self.min_loss is None else min(self.min_loss, h.loss)
        self.kept = h.to_json()
        return {"health": self.kept,
                "health_ref": {"param_norm": self.norm0, "min_loss": self.min_loss}}


def _pos(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) and math.isfinite(x) and x > 0 else None

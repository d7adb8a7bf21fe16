"""Orbax checkpoints of a whole training state, with a JSON sidecar of host-side counters."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import jax
import orbax.checkpoint as ocp

from qrl.errors import ConfigError

logging.getLogger("absl").setLevel(logging.ERROR)


class Checkpoints:
    """Save and restore `(state pytree, meta dict)` pairs under `directory`, newest kept."""

    def __init__(self, directory: Path, keep: int = 2) -> None:
        self.directory = Path(directory).resolve()
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def latest(self) -> int | None:
        """The newest saved step, or None."""
        return self._manager.latest_step()

    def save(self, step: int, state: Any, meta: dict[str, Any]) -> None:
        """Write a checkpoint and wait until it is on disk."""
        args = ocp.args.Composite(state=ocp.args.StandardSave(state),
                                  meta=ocp.args.JsonSave(meta))
        self._manager.save(step, args=args, force=True)
        self._manager.wait_until_finished()

    def restore(self, like: Any, step: int | None = None) -> tuple[Any, dict[str, Any]]:
        """The state (shaped like `like`) and meta of `step` (default: the newest)."""
        step = self.latest() if step is None else step
        if step is None:
            raise ConfigError(f"no checkpoint in {self.directory}; start a new run instead")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
        args = ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                  meta=ocp.args.JsonRestore())
        try:
            restored = self._manager.restore(step, args=args)
        except (ValueError, OSError, KeyError, TypeError) as err:
            # what a damaged (JSON, tensorstore: ValueError; a missing file: OSError) or
            # foreign (structure mismatch: ValueError, KeyError, TypeError) checkpoint raises
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ConfigError(
                f"checkpoint {step} in {self.directory} cannot be read ({first[:200]}); "
                "delete that step's folder to fall back to an older one, or start a new run"
            ) from None
        return restored["state"], restored["meta"]

    def restore_part(self, part: dict[str, Any], step: int | None = None
                     ) -> tuple[Any, dict[str, Any]]:
        """Only the named part of a saved state, e.g. `{"train": {"params": like}}` (the
        online network), and the meta of `step` (default: the newest); nothing else (the
        replay buffer) is read."""
        step = self.latest() if step is None else step
        if step is None:
            raise ConfigError(f"no checkpoint in {self.directory}; train the run first")
        device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        item = jax.tree.map(ocp.utils.to_shape_dtype_struct, part)
        restore_args = jax.tree.map(
            lambda s: ocp.ArrayRestoreArgs(dtype=s.dtype, sharding=device), item)
        args = ocp.args.Composite(
            state=ocp.args.PyTreeRestore(item=item, restore_args=restore_args,
                                         partial_restore=True),
            meta=ocp.args.JsonRestore())
        try:
            restored = self._manager.restore(step, args=args)
        except (ValueError, OSError, KeyError, TypeError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ConfigError(f"checkpoint {step} in {self.directory} has no readable "
                              f"{'/'.join(_keys(part))} ({first[:200]})") from None
        return restored["state"], restored["meta"]

    def close(self) -> None:
        self._manager.close()


def _keys(tree: dict[str, Any]) -> list[str]:
    """The chain of single keys at the top of a nested dict (for messages)."""
    keys = []
    while isinstance(tree, dict) and len(tree) == 1:
        key = next(iter(tree))
        keys.append(str(key))
        tree = tree[key]
    return keys
